# Firm FR (ev.fr_delivery: firm): an EV host's answer to a first-round /tso/day_ahead
# (first_round = true). reserve_kw is R̂, the most of the scheduled R~ each of its EVs can hold in every period
# with every energy target met (ev_agents.firm_reserve), kW of one vehicle; the TSO re-plans with
# the offers of all hosts (tso_node.firm_replan). Published on /ev/reserve_offer (reliable,
# transient_local, depth 1 per host).

std_msgs/Header header                 # stamp: simulated time of the offer
string host                            # the EV host's node name
string day                             # the scheduled day it answers, ISO date
uint32 n_periods                       # periods of that schedule
string[] ev_id                         # the host's EV agents
float64[] reserve_kw                   # [n_periods x n_ev] R̂, row-major

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
