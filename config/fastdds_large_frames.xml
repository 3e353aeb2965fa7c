<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for a camera driver that publishes large frames BEST EFFORT (sensor-data QoS).
  Use it in the camera's process, not the monitor's:
      FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/config/fastdds_large_frames.xml ros2 run <camera> ...
  Why: Fast DDS's default shared-memory segment is 512 KB, so a 1.2 MB frame (1280 x 960 mono8)
  does not fit and best-effort delivery between processes on one host loses most frames
  (measured 2026-12-15 with `radist play --reliability best_effort`: 4 of 12 frames arrived; with
  this profile in the publisher 12 of 12; in the subscriber only, 3 and 7 of 12). A segment of 16 MB
  holds a dozen full frames. Reliable publishers do not need it: the monitor follows their QoS.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large_frames</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_frames" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large_frames</transport_id>
      </userTransports>
      <useBuiltinTransports>true</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
