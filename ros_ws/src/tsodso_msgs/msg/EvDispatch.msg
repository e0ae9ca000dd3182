# Stage 2: one EV host's dispatch for one tick (paper eqs. action, tran_meesc, tran_meesd).
# Published on /ev/dispatch by every EV host before the DSO solves the tick.
# Sign conventions: p_kw positive = charging (drawn from the grid); q_kvar positive = injecting
# reactive power into the grid; fr_kw is the upward FR reserve R the EV holds this tick.

std_msgs/Header header
uint32 tick
string host                            # node name of the EV host
string policy_sha256                   # hash of the policy that produced these actions

string[] ev_id
uint32[] bus                           # IEEE bus of each EV's charging station
bool[] connected
float64[] p_kw
float64[] q_kvar
float64[] fr_kw
float64[] fr_scheduled_kw              # R~ from the day-ahead schedule
float64[] energy_kwh                   # energy at the start of the tick

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
