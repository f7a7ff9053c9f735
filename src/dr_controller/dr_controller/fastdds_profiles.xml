<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The project's Fast DDS defaults (rmw_fastrtps_cpp), set by dr_controller.node_runtime
  when FASTRTPS_DEFAULT_PROFILES_FILE is not set already.

  A participant that dies without leaving (SIGKILL, a crash) stays matched until its
  lease runs out; until then every reliable writer keeps serving its dead readers, and
  the lockstep loop ran at 800-1,800 samples/s instead of ~6,000 for the 20 s of Fast
  DDS's default lease. With a 3 s lease (the controller's default supervisor_timeout),
  announced every 0.5 s (six announcements may be missed before a live participant is
  taken for dead), the loop is back at full speed within the lease.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="adaptive_dr_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>3</sec></leaseDuration>
            <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
