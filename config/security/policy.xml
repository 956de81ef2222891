<?xml version="1.0" encoding="UTF-8"?>
<!-- DDS Security policy of the hydro rig graph (SROS2 policy 0.2.0), one enclave per
     process: `hydro keystore init DIR` makes a keystore from it; hydro launch's secure
     option and the launch files' secure:=true run each node in its enclave (docs/safety.md).
     Every enclave may subscribe to every topic and serve its own services. It may publish
     only what it names (DDS permissions deny the rest): every node its log, parameters,
     diagnostics and /rig/estop (a stop is never refused); the valve sides the sensors; only
     the servo, the experiment and the calibration /valve/command; only the operator (and
     the calibration, which arms) /rig/arm and /rig/estop_reset. Only the operator may call
     a service (change_state to arm, estop_reset, set_parameters). No DENY rules: Cyclone
     refuses to create a topic that a DENY rule names, even for reading it. -->
<policy version="0.2.0">
  <enclaves>
    <!-- the SIL plant: the valve side in simulation -->
    <enclave path="/hydro/plant_sim">
      <profiles>
        <profile ns="/" node="plant_sim">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/rig/pressure/cap</topic>
            <topic>/rig/pressure/rod</topic>
            <topic>/rig/joint_states</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the CANopen master: the valve side on the rig -->
    <enclave path="/hydro/can_driver">
      <profiles>
        <profile ns="/" node="can_driver">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/rig/pressure/cap</topic>
            <topic>/rig/pressure/rod</topic>
            <topic>/rig/joint_states</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the force servo: the node that commands the valve -->
    <enclave path="/hydro/force_servo">
      <profiles>
        <profile ns="/" node="force_servo">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/valve/command</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- identification experiments: the spool (spool mode) or F^d (force mode) -->
    <enclave path="/hydro/experiment">
      <profiles>
        <profile ns="/" node="experiment">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/valve/command</topic>
            <topic>/servo/force_ref</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the pendulum balancer: F^d -->
    <enclave path="/hydro/balancer">
      <profiles>
        <profile ns="/" node="balancer">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/servo/force_ref</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the bag: reads everything, latches the e-stop when it cannot write -->
    <enclave path="/hydro/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the Foxglove viewer: reads, and its derived channels -->
    <enclave path="/hydro/viewer">
      <profiles>
        <profile ns="/" node="viewer">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/view/*</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- hydro calibrate: arms the valve and sweeps its setpoint for the null -->
    <enclave path="/hydro/calibrate">
      <profiles>
        <profile ns="/" node="calibrate">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the operator's tools (ros2cli, a console): arm, e-stop, reset, services -->
    <enclave path="/hydro/operator">
      <profiles>
        <profile ns="/" node="operator">
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>/diagnostics</topic>
            <topic>/hydro/parameters</topic>
            <topic>/rig/estop</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
            <topic>/rig/operator_heartbeat</topic>
          </topics>
          <services reply="ALLOW">
            <service>/*</service>
          </services>
          <services request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
