# Stage 2: the DSO's settled state of one 15-minute tick (DistFlow SOCP, paper Sec. III.B.7).
# Published on /dso/grid_state after every tick. Arrays over buses are in IEEE bus order.
# Sign conventions:
#   p_lmp / q_lmp: duals of the nodal balances (eqs. acpowerbalance, rcpowerbalance); a positive
#                  P-LMP is the cost of one more kW of demand at that bus.
#   p_inj / q_inj: net injection into the grid at the bus from loads, PV, DG and EVs
#                  (positive = into the grid); the substation's import is not included.
#   branch flows:  sending-end flow from branch_from_bus towards branch_to_bus.

std_msgs/Header header                 # stamp: simulated time at the start of the tick
uint32 tick                            # 0 .. n_ticks-1
uint32 n_ticks
string feeder                          # "ieee33" | "ieee69"
string time_iso                        # wall-clock time of the simulated tick (ISO 8601)

uint32[] bus                           # IEEE bus numbers (1-based)
float64[] p_lmp_gbp_per_kwh
float64[] q_lmp_gbp_per_kvarh
float64[] voltage_pu
float64[] p_inj_kw
float64[] q_inj_kvar

uint32[] branch_from_bus
uint32[] branch_to_bus
float64[] branch_p_kw
float64[] branch_q_kvar
float64[] branch_loading_pct           # current / ampacity * 100

float64 losses_kw
float64 substation_p_kw                # import from the transmission system
float64 substation_q_kvar
float64 substation_price_gbp_per_kwh   # lambda^T used for this tick
float64[] dg_p_kw
float64[] dg_q_kvar
float64[] pv_curtailment_kw
float64 relaxation_gap_pu              # max over branches of l*v - P^2 - Q^2 (0 = exact)

bool feasible                          # false: voltage/ampacity slack was needed
uint32 n_voltage_violations
uint32 n_ampacity_violations
float64 max_voltage_violation_pu
float64 max_ampacity_violation_pct
string solver_status
float64 solve_time_ms
float64 cost_gbp_per_h                 # optimal objective (eq. dso obj)
uint32 n_ev_missing                    # expected EV hosts that missed the deadline (their EVs idle)
string[] settled_hosts                 # hosts whose dispatch this tick settled; any other host's
                                       # EVs were settled idle (P = Q = R = 0) this tick
uint32 n_dispatch_rejected            # /ev/dispatch messages rejected so far this day (stray
                                       # host, EVs outside its group, ...; never settled)
string[] settled_dispatch_sha256       # run.security: signed: per settled_hosts entry, the
                                       # payload_sha256 of the dispatch settled for that host, so
                                       # a host can tell its own dispatch from another's

# Signature (run.security: signed; all empty when off): dso_node's, over (kind "grid_state",
# run_id, tick, "dso_node", payload_sha256 of the fields a host settles on: tsodso_core.signed).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
