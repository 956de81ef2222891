<?xml version="1.0" encoding="UTF-8"?>
<!-- DDS Security policy of the hydro rig graph (SROS2 policy 0.2.0), one enclave per
     process: `hydro keystore init DIR` makes a keystore from it, hydro launch's secure
     option and the launch files' secure:=true run each node in its enclave (docs/safety.md).
     Every enclave may read and write the graph (DENY rules are checked first), except:
     only the servo, the experiment and the calibration may publish /valve/command; only
     the operator (and the calibration, which arms) may arm, reset an e-stop or change a
     lifecycle state. Anyone may publish /rig/estop: a stop is never refused. -->
<policy version="0.2.0">
  <enclaves>
    <!-- the SIL plant: the valve side in simulation -->
    <enclave path="/hydro/plant_sim">
      <profiles>
        <profile ns="/" node="plant_sim">
          <topics publish="DENY">
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the CANopen master: the valve side on the rig -->
    <enclave path="/hydro/can_driver">
      <profiles>
        <profile ns="/" node="can_driver">
          <topics publish="DENY">
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the force servo: the one node that commands the valve -->
    <enclave path="/hydro/force_servo">
      <profiles>
        <profile ns="/" node="force_servo">
          <topics publish="DENY">
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- identification experiments: command the valve in spool mode -->
    <enclave path="/hydro/experiment">
      <profiles>
        <profile ns="/" node="experiment">
          <topics publish="DENY">
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the pendulum balancer: F^d only -->
    <enclave path="/hydro/balancer">
      <profiles>
        <profile ns="/" node="balancer">
          <topics publish="DENY">
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the bag: reads everything, latches the e-stop when it cannot write -->
    <enclave path="/hydro/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <topics publish="DENY">
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the Foxglove viewer: reads -->
    <enclave path="/hydro/viewer">
      <profiles>
        <profile ns="/" node="viewer">
          <topics publish="DENY">
            <topic>/valve/command</topic>
            <topic>/rig/arm</topic>
            <topic>/rig/estop_reset</topic>
          </topics>
          <services request="DENY">
            <service>/*/change_state</service>
            <service>/*/estop_reset</service>
          </services>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- hydro calibrate: arms the valve for the null sweep -->
    <enclave path="/hydro/calibrate">
      <profiles>
        <profile ns="/" node="calibrate">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the operator's tools (ros2cli, a console): arm, e-stop, reset -->
    <enclave path="/hydro/operator">
      <profiles>
        <profile ns="/" node="operator">
          <topics publish="DENY">
            <topic>/valve/command</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <services reply="ALLOW" request="ALLOW">
            <service>/*</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
