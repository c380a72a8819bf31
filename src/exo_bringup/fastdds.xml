<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS settings for exo runs (exo run points FASTRTPS_DEFAULT_PROFILES_FILE here).

     Host-only transports (docs/safety.md): UDPv4 on the loopback interface only, and
     shared memory, in place of the built-in transports, which listen on every interface
     and answer unicast from other hosts. Every socket of a run is then bound to 127.0.0.1
     (its multicast discovery joins the group on lo only), so no other host can read or
     write the graph, while any process on this host with Fast DDS's defaults still
     discovers the run (over loopback) and talks to it (over shared memory). rmw_fastrtps
     replaces these transports by its own, on every interface, when
     ROS_AUTOMATIC_DISCOVERY_RANGE is LOCALHOST; exo_bringup.environment sets
     SYSTEM_DEFAULT so that this profile decides.

     Six participants start at once on two cores; with the default five initial
     announcements 100 ms apart one of them is sometimes missed and found only by
     the next periodic announcement, 3 s later. More, faster initial announcements
     and a 1 s period bound the start-up. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>exo_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>exo_shared_memory</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="exo_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>exo_loopback_udp</transport_id>
        <transport_id>exo_shared_memory</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>40</count>
            <period><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          <leaseDuration><sec>10</sec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <!-- A reader that lost a packet asks for it again when the writer's heartbeat
       comes; the default 3 s period can hold a busy reader's later samples back
       (in-order delivery) past the end of a short run. -->
  <data_writer profile_name="exo_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
