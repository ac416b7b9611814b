uint64 timestamp				# time since system start (microseconds)
uint32 noutputs				    # valid outputs
float32[16] output				# output data, in natural output units
