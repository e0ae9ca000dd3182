# Stage 1: the TSO's day-ahead frequency-constrained unit commitment, priced with the commitment
# fixed (paper Sec. III.A). Published on /tso/day_ahead (reliable, transient_local, depth 1).
# Per-period matrices are flattened row-major: index [period * n_columns + column].
# Sign conventions: generation and reserve >= 0; EV reserve is upward FR (power the EVs can cut or
# inject after the largest infeed loss).

std_msgs/Header header                 # stamp: simulated time the schedule was solved
string scenario                        # scenario name
string day                             # scheduled day, ISO date (YYYY-MM-DD)
float64 period_s                       # length of one period (900 s = 15 min)
uint32 n_periods                       # periods in the day (96)
bool first_round                       # true: firm FR's first round, awaiting the EVs' reserve
                                       # offers (/ev/reserve_offer, ev.fr_delivery: firm); the
                                       # re-planned, final schedule follows (false: final)

string[] bus_names                     # transmission buses (case numbering, "1".."6")
float64[] lmp_gbp_per_mwh              # [n_periods x n_buses] nodal-balance duals (eq. energy bal)
uint32 dso_bus_index                   # 0-based index into bus_names of the bus feeding the DSO

float64[] fr_price_gbp_per_mw_h        # [n_periods] lambda^FR (eq. dual_fr), GBP per MW of FR reserve per hour
float64[] inertia_mws                  # [n_periods] system inertia H_t (eq. tso inertia), MW*s

string[] unit_names                    # thermal units
uint8[] commitment                     # [n_periods x n_units] 1 = on
float64[] gen_mw                       # [n_periods x n_units] dispatch
float64[] gen_reserve_mw               # [n_periods x n_units] FR reserve R^gen

float64[] ev_reserve_mw                # [n_periods] total EV FR reserve at TSO scale
string[] ev_agent_ids                  # simulated EV agents
float64[] ev_reserve_kw                # [n_periods x n_agents] R~ scheduled to each agent

float64 largest_loss_mw                # P^L
float64 f0_hz                          # nominal frequency
float64 max_deviation_hz               # Delta f bar (nadir limit is f0 - this)
float64 rocof_limit_hz_per_s           # RoCoF bar
float64 t_gen_s                        # FR delivery time of generators
float64 t_ev_s                         # FR delivery time of EVs

string commitment_status               # MIP solver status (e.g. "optimal", "time_limit")
float64 mip_gap                        # relative MIP gap reached
bool time_limit_reached                # true: incumbent returned at the time limit
string pricing_status                  # convex re-solve status
float64 commitment_solve_s
float64 pricing_solve_s

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
