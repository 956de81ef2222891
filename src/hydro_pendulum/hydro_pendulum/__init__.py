"""hydro_pendulum: the inverted-pendulum balancer laws and the balancer node."""
