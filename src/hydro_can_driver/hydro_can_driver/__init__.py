"""hydro_can_driver: the rig's CAN database, the driver node and an emulated rig."""
