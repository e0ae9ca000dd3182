# Learning: the shared policy's parameters theta^k, broadcast by the trainer on /lapg/policy
# (reliable, transient_local, depth 1: a host that (re)joins gets the current iteration).
# Tensors are the trainable parameters in ev_agents.checkpoint.parameter_layout order (the
# policy's named_parameters: actor first, then critic), flattened row-major and concatenated.
# One iteration = one episode = one day (Algorithm 1): the hosts run `day` with theta^k, then
# upload the innovations that pass the selection rule.

std_msgs/Header header
uint32 iteration                       # k
uint32 n_iterations                    # iterations of the run; iteration == n_iterations: done
string algo                            # la-dppo | dppo
string day                             # the episode's day, YYYY-MM-DD
uint32 seed                            # run seed: hosts derive the per-agent action noise from it
string policy_sha256                   # ev_agents.checkpoint.state_dict_sha256 of theta^k
string[] tensor_names
uint32[] tensor_ndim                   # number of dimensions of each tensor
uint32[] tensor_shape                  # all tensors' shapes, concatenated
float32[] parameters
float64[] obs_norm_mean                # the running observation normalisation of theta^k
float64[] obs_norm_var
float64 obs_norm_count
float64 selection_threshold            # right-hand side of the LAPG selection rule (eq. condition)
uint32 max_staleness                   # iterations after which an agent uploads regardless

# Signature (run.security: signed; all empty when off): tsodso_core.signing. payload_sha256 is
# the SHA-256 of this message's payload (tsodso_core.signed); signature is the sender's Ed25519
# signature (hex) over (kind, run_id, the tick or iteration, the sender, payload_sha256).
string run_id                          # the run's nonce: see RunAnnouncement.msg
string payload_sha256
string signature
