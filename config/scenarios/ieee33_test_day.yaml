# The paper's two-stage setting (Sec. V.A): modified 6-bus transmission network (TSO), modified
# IEEE 33-bus feeder (DSO) and 120 EVs on two charging-station groups, one December test day.
# Every modification of the case is written here (line data is not altered). Sizes and reasons:
# see dso_node.devices.default_setup. Demand/PV: SimBench 2016 15-min profiles (the paper used
# Ausgrid data), case loads as each bus's peak.
name: ieee33_test_day
seed: 7
day: 2016-12-07            # a Wednesday of the December test month
n_ticks: 96                # 15-minute ticks from midnight
dso:
  feeder: ieee33           # pandapower.networks.case33bw (Baran & Wu), 12.66 kV
  load_scale: 1.0
  settings:
    v_min_pu: 0.95
    v_max_pu: 1.05
    v_root_pu: 1.0
    epsilon_gd: 0.05       # price of substation kvarh relative to lambda^T (assumption)
  pv_units:                # about 43 % of the 3.7 MW peak: "high PV penetration"
    - {bus: 3, installed_kw: 500.0, inverter_kva: 550.0, profile: PV1}
    - {bus: 14, installed_kw: 300.0, inverter_kva: 330.0, profile: PV2}
    - {bus: 25, installed_kw: 400.0, inverter_kva: 440.0, profile: PV3}
    - {bus: 30, installed_kw: 400.0, inverter_kva: 440.0, profile: PV4}
  dg_units:                # a 500 kW diesel genset at bus 17 (the paper's DG bus)
    - {name: diesel, bus: 17, p_min_kw: 0.0, p_max_kw: 500.0, s_max_kva: 625.0,
       min_power_factor: 0.8, cost_p_gbp_per_kwh: 0.25, cost_q_gbp_per_kvarh: 0.01}
  stations:                # the paper's two charging-station groups
    - {name: office, kind: office, bus: 3}
    - {name: home, kind: home, bus: 13}
  substation_price:
    source: tso            # the LMP of the TSO bus feeding the DSO (constant | csv | tso)
tso:
  enabled: true
  case: ../cases/tso_6bus.yaml
  mip_gap: 0.01
  node_limit: 1000         # SCIP nodes: the deterministic stop (same commitment on any machine)
  time_limit_s: 600.0      # safety net only; an incumbent it returns is flagged machine-dependent
ev:
  n_ev: 120                # the paper's 120 EVs, split evenly over the two station groups
  fleet:
    # Each simulated EV stands for 50 identical vehicles at the TSO: transmission bus 6 serves
    # 50 copies of this feeder and fleet, of which the DSO simulates one (6,000 EVs, ~50 MW of
    # FR at most, the order of the paper's 56 MW).
    cohort_size: 50
  hosts: per_station       # one EV host node per charging-station group
  policy: la-dppo-ieee33-120ev-guarded-seed1.pt  # LA-DPPO trained under the defaults (declared, presence filter, KL-guarded rate; policies/README.md); rule:price_following, rule:uncoordinated for comparison
  kappa_gbp_per_kw_h: 0.05 # penalty per kW of scheduled FR not held, per hour (eq. reward dso)
run:
  pacing: fast
  dispatch_deadline_s: 5.0
