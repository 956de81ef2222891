<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for hydro rig: loopback only, unicast discovery, no multicast.
     Applied by hydro's DDS transport unless CYCLONEDDS_URI is already set. On the rig PC
     with ROS 2, point CYCLONEDDS_URI at a copy that names the rig's interface instead. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo" multicast="false" />
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1" />
      </Peers>
    </Discovery>
    <Internal>
      <!-- one datagram a sample at 1 kHz: room for a reader's stall of a second; the
           kernel grants at most net.core.rmem_max (docs/rig-pc.md) -->
      <SocketReceiveBufferSize max="16MiB" />
    </Internal>
  </Domain>
</CycloneDDS>
