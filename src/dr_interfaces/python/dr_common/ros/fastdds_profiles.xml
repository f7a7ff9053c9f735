<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The project's Fast DDS defaults (rmw_fastrtps_cpp), set by dr_common.ros.node_runtime
  when FASTRTPS_DEFAULT_PROFILES_FILE is not set already.

  A participant that dies without leaving (SIGKILL, a crash) stays matched until its
  lease runs out; until then every reliable writer keeps serving its dead readers, and
  the lockstep loop ran at 800-1,800 samples/s instead of ~6,000 for the 20 s of Fast
  DDS's default lease. With a 3 s lease (the controller's default supervisor_timeout),
  announced every 0.5 s (six announcements may be missed before a live participant is
  taken for dead), the loop is back at full speed within the lease.

  A reader holds at most max_samples samples not yet taken; Fast DDS's default is 5,000,
  and rmw_fastrtps_cpp does not raise it for a deep KEEP_LAST history. A reader that
  fell more than 5,000 samples behind (the recorder under load, a burst of samples)
  then stalled for good: seen in bench/bench_soak.py (the recorder stuck at sample
  42,100 of 50,000 while the plant went on) and reproduced by a slow reader of a
  20,000-sample burst (5,158 arrived; all 20,000 with these limits). The limits below
  match the per-sample topics' history (dr_common.ros.topics.SAMPLE_DEPTH, 100,000).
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
    <data_reader profile_name="adaptive_dr_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>100000</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>100000</max_samples_per_instance>
          <allocated_samples>1000</allocated_samples>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
