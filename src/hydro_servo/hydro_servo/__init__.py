"""hydro_servo: the conventional and the proposed 2DOF force servos and the servo node."""
