name: ieee33_train
seed: 7
day: '2016-03-02'
n_ticks: 96
dso:
  feeder: ieee33
  settings:
    v_min_pu: 0.95
    v_max_pu: 1.05
    v_root_pu: 1.0
    epsilon_gd: 0.05
  load_scale: 1.0
  bus_types: {}
  pv_units:
  - bus: 3
    installed_kw: 500.0
    inverter_kva: 550.0
    profile: PV1
  - bus: 14
    installed_kw: 300.0
    inverter_kva: 330.0
    profile: PV2
  - bus: 25
    installed_kw: 400.0
    inverter_kva: 440.0
    profile: PV3
  - bus: 30
    installed_kw: 400.0
    inverter_kva: 440.0
    profile: PV4
  dg_units:
  - name: diesel
    bus: 17
    p_min_kw: 0.0
    p_max_kw: 500.0
    s_max_kva: 625.0
    min_power_factor: 0.8
    cost_p_gbp_per_kwh: 0.25
    cost_q_gbp_per_kvarh: 0.01
  stations:
  - name: office
    kind: office
    bus: 3
  - name: home
    kind: home
    bus: 13
  substation_price:
    source: tso
    gbp_per_kwh: 0.12
    csv_path: ''
tso:
  enabled: true
  case: /work/main/config/cases/tso_6bus.yaml
  time_limit_s: 30.0
  mip_gap: 0.01
ev:
  n_ev: 120
  fleet:
    cohort_size: 50
  hosts: per_station
  policy: rule:price_following
  policy_dir: /work/main/policies
  kappa_gbp_per_kw_h: 0.05
run:
  pacing: fast
  real_time_factor: 60.0
  dispatch_deadline_s: 5.0
  tso_wait_s: 120.0
  external_hosts: []
  wait_for_subscribers: 0
  wait_for_subscribers_s: 30.0
  out_dir: runs
train:
  algo: la-dppo
  iterations: 10000
  seed: 0
  days: []
  hidden_sizes:
  - 400
  - 300
  actor_lr: 0.001
  critic_lr: 0.0001
  adam_eps: 1.0e-05
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  epochs: 1
  minibatches: 1
  entropy_coef: 0.0
  reward_scale: 100.0
  lapg_d: 10
  lapg_xi: 0.1
  lapg_sigma2: -1.0
  threshold_basis: gradient
  max_staleness: 2
  checkpoint_every: 100
