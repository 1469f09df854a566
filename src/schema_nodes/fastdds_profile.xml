<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS participant profile of every process of a run (schema_nodes/middleware.py):
     UDPv4 instead of the built-in transports (under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
     rmw_fastrtps adds a shared-memory transport of its own after reading this; see
     middleware.py), and unicast discovery announcements to the ports
     of participant ids 0-119 of the domain (its whole port range) instead of Fast DDS's
     default of the first few: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, discovery is
     unicast to these ports only, and per-node conflict hosting has 73 participants. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>khepera_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>120</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="khepera_run" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>khepera_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
