# slung: one step of the firmware core, logged just before it runs.
# The inputs logged since the previous core_step are the ones this step read; the outputs logged
# after it, up to the next one, are what it returned. Replaying a daemon's log feeds the core the
# same inputs at the same times, so it must return the same outputs.
uint64 timestamp # the step's time on the daemon's clock (us), the core's now_us
