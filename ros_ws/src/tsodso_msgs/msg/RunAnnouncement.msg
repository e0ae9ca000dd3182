# run.security: signed: the nonce naming one run, latched by the party that opens it (the DSO on
# /dso/run for the day's dispatches; reliable, transient_local, depth 1). Every message signed
# for that run carries it as run_id, so a validly signed message recorded in another run is
# rejected as a replay. Signed by its sender: kind "run", sequence 0, over the digest of
# (day, run_id). The TSO's schedule and the trainer's /lapg/policy carry their own run_id.

std_msgs/Header header
string sender                          # node name of the announcing party
string day                             # the day it runs, ISO date ('' in train mode: many days)
string run_id                          # 128-bit nonce, hex
string payload_sha256
string signature
