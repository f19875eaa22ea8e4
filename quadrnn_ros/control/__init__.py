"""What flies on the drone: the RNN observer, the backstepping and PID laws, the supervisor."""
