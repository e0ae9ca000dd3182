# Training scenario of the shared EV policy on the 69-bus feeder (issue 21 §4): the scalability
# setting of ieee69_test_day.yaml (modified 6-bus transmission network, modified IEEE 69-bus
# feeder with eight charging-station groups) with 700 EVs, a training day and the train: section
# of ieee33_train.yaml. Training draws its days from January-November only; December is the test
# month. reports/learning-69bus/run.sh trains on it.
name: ieee69_train
seed: 7
day: 2016-03-02            # a training day
n_ticks: 96
dso:
  feeder: ieee69
  load_scale: 1.0
  settings: {v_min_pu: 0.95, v_max_pu: 1.05, v_root_pu: 1.0, epsilon_gd: 0.05}
  pv_units:
    - {bus: 12, installed_kw: 300.0, inverter_kva: 330.0, profile: PV1}
    - {bus: 27, installed_kw: 300.0, inverter_kva: 330.0, profile: PV2}
    - {bus: 50, installed_kw: 400.0, inverter_kva: 440.0, profile: PV3}
    - {bus: 64, installed_kw: 400.0, inverter_kva: 440.0, profile: PV4}
    - {bus: 35, installed_kw: 200.0, inverter_kva: 220.0, profile: PV5}
  dg_units:                # at bus 61, the feeder's largest load at the weak end of lateral 53-65
    - {name: diesel, bus: 61, p_min_kw: 0.0, p_max_kw: 500.0, s_max_kva: 625.0,
       min_power_factor: 0.8, cost_p_gbp_per_kwh: 0.25, cost_q_gbp_per_kvarh: 0.01}
  stations:
    - {name: cs1, kind: home, bus: 11}
    - {name: cs2, kind: office, bus: 21}
    - {name: cs3, kind: home, bus: 27}
    - {name: cs4, kind: home, bus: 35}
    - {name: cs5, kind: home, bus: 46}
    - {name: cs6, kind: home, bus: 50}
    - {name: cs7, kind: home, bus: 65}
    - {name: cs8, kind: office, bus: 61}
  substation_price: {source: tso}
tso:
  enabled: true
  case: ../cases/tso_6bus.yaml
  mip_gap: 0.01
  node_limit: 1000         # SCIP nodes: the deterministic stop (same commitment on any machine)
  time_limit_s: 600.0      # safety net only; an incumbent it returns is flagged machine-dependent
ev:
  n_ev: 700
  fleet:
    cohort_size: 12        # 700 x 12 = 8,400 vehicles at the TSO (500 x 12 = 6,000 as on 33-bus)
  hosts: per_station
  policy: rule:price_following
  kappa_gbp_per_kw_h: 0.05
run:
  pacing: fast
  dispatch_deadline_s: 5.0
train:                     # lapg_trainer; every key and its range: lapg_trainer.config.TrainConfig
  algo: la-dppo            # la-dppo | dppo | ppo
  iterations: 10000        # episodes (days), the paper's 10,000
  seed: null               # null: the scenario's seed
  days: []                 # empty: every training day (January-November)
  hidden_sizes: [400, 300] # paper
  min_std: 0.05            # std floor: Softplus(.) + min_std (1e-3 let a seed collapse)
  actor_lr: 0.001          # paper (the largest: target_kl lowers it after too big a step)
  target_kl: 0.01          # KL-guarded actor rate (reports/learning-front, "The rate question")
  critic_lr: 0.0001        # paper
  gamma: 0.99              # paper
  clip_epsilon: 0.2        # paper
  gae_lambda: 0.95
  epochs: 1                # one gradient exchange per iteration: agents x iterations rounds
  minibatches: 1
  entropy_coef: 0.0
  mean_bound_coef: 1.0     # the actor's bound term on its pre-Tanh mean (reports/learning-bound)
  advantage_norm: agent    # each agent standardises its own day's advantages
  reward_scale: 1.0        # GBP as they are: the critic's targets are O(1)
  lapg_d: 10
  lapg_xi: 0.1
  lapg_sigma2: null        # null: estimated each iteration (lapg_trainer.lapg)
  threshold_basis: gradient
  max_staleness: 2
  checkpoint_every: 100
