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

# The last step, measured here when θ^k arrived (lapg_trainer.edge): θ^k against θ^{k−1} on
# episode k−1 of this host's agents among the fleet's first 16 (the agents the offline trainer
# measures). The trainer adds the sums over the hosts: the KL that guards the actor's rate.
bool step_measured                     # false: no such agents here, or no episode k−1 learned
float64 step_kl_sum                    # Σ over their decision ticks of (ζ − 1) − log ζ
uint32 step_n_clipped                  # of those ticks, the ones with |ζ − 1| > clip ε
uint32 step_n_decisions                # their decision ticks (plugged in)

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
