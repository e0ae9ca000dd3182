# Learning: the shared policy's parameters theta^k, broadcast by the trainer on /lapg/policy.
# Tensors are flattened in state_dict order and concatenated into `parameters`.

std_msgs/Header header
uint32 iteration                       # k
string policy_sha256
string[] tensor_names
uint32[] tensor_ndim                   # number of dimensions of each tensor
uint32[] tensor_shape                  # all tensors' shapes, concatenated
float32[] parameters
float64 selection_threshold            # right-hand side of the LAPG selection rule (eq. condition)
