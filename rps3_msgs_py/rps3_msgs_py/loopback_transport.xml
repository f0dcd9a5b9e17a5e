<?xml version="1.0" encoding="UTF-8" ?>
<!-- The rps3 graph's transport (rps3_msgs_py.contract.TRANSPORT_PROFILE): every participant
     receives its user data over UDP on the loopback interface only. rmw_fastrtps registers the
     shared-memory transport itself under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; with no
     shared-memory locator announced, no peer writes into this process's shared-memory ports, which
     a SIGKILL leaves behind (docs/real-time.md, "Restarts and late joiners"). Discovery is as
     rmw_fastrtps sets it for LOCALHOST. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="rps3_loopback_udp" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
</profiles>
