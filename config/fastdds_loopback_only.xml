<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS 3.x profile: keep a ROS 2 graph on this host, with no IP socket at all.

  Every participant of a process that loads this file (FASTDDS_DEFAULT_PROFILES_FILE) uses
  only the shared-memory transport: discovery and data go through /dev/shm, so nothing is
  sent to or received from any network interface, loopback included (docs/safety.md,
  "DDS exposure"). Processes without this profile cannot see the graph, and it cannot see
  them: start every tool that should talk to the graph with the same two variables.

  Set ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT with it (launch/paper_spiral.launch.yaml
  does): with LOCALHOST, rmw_fastrtps_cpp adds a UDPv4 listening locator and the initial
  peer 127.0.0.1 to the participant, and Fast DDS then opens UDP sockets on 0.0.0.0 and on
  the external interface despite this profile (measured with the Fast DDS 3.2.3 of the
  ROS 2 Kilted wheels); with SUBNET it adds the hosts of ROS_STATIC_PEERS as UDPv4 peers.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>shm_only</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="auv_nacfb_loopback_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>shm_only</transport_id>
        </userTransports>
        <!-- no builtin UDPv4 (nor the builtin SHM next to it): only the transport above -->
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- A reliable writer's heartbeat every 0.1 s instead of 3 s: readers acknowledge
         within it, so plant_sim's wait for the last messages to be acknowledged at the end
         of a run (wait_for_all_acked) takes tens of ms, not 2 s for /diagnostics. -->
    <data_writer profile_name="auv_nacfb_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
