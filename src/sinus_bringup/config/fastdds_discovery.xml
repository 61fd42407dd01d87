<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS discovery timing for the sinus teleoperation graph (env.sh points
  FASTRTPS_DEFAULT_PROFILES_FILE here unless it is already set).

  Why: a node can only hear a publisher once discovery has matched it, and the graph can
  only name an intruder once discovery has told it the intruder's node. With Fast DDS's
  defaults (a participant announcement every 3 s) a new node on a loaded two-core
  machine was matched 1.6-2.5 s after it started publishing; announcing every 0.25 s
  brought that to 0.2 s or less (docs/architecture.md, "Safety"). The lease is shortened
  to match, so a killed node leaves the graph within 10 s instead of 20 s.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="sinus_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseDuration><sec>10</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
