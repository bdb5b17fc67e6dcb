<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS (the default RMW of ROS 2 Jazzy) profile for raw camera images on one machine.
     Fast DDS shares one 0.5 MB shared-memory segment per participant by default: raw images
     larger than a few hundred kB then get lost (measured here: 480x270 bgr8 at 5 cameras x 5 Hz,
     about 30% delivered). This profile uses a 64 MB segment (and UDP for other hosts).
     Use it for the cameras and the node: export FASTRTPS_DEFAULT_PROFILES_FILE=<this file>.
     Compressed images (compressed: true) do not need it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
