# Learning: one EV host's report after an episode, on /lapg/report (reliable). It names the
# agents that skipped their upload, so the trainer never waits on silence; it is counted apart
# from gradient uploads. It also carries the moments of the observations the host's agents saw,
# which the trainer merges into the running observation normalisation.

std_msgs/Header header
string host
uint32 iteration                       # k of the episode reported
string[] uploaded_agent_ids            # agents whose innovation was uploaded (incl. forced)
string[] forced_agent_ids              # of those, the ones forced by the maximum staleness
string[] skipped_agent_ids             # agents that passed the selection rule's skip test
uint64 upload_bytes                    # serialised bytes of this host's UploadInnovation requests
float64 obs_count                      # observations behind the moments below
float64[] obs_mean
float64[] obs_var
float64 episode_reward_gbp             # sum over this host's agents and the day's ticks

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
