<?xml version="1.0" encoding="UTF-8"?>
<!-- The inspection mission of thesis §3.8.2, guarded by the failsafes.

     The six stages (mission/stages.xml) run only while every guard holds; the first guard that
     fails halts them, latches the abort (a condition that recovers must not restart the mission)
     and runs the failsafe (mission/failsafe.xml), which then reports FAILURE: the drone is down,
     the mission not done. Root blackboard entries (written by `labdrone run` from the lab
     description, the CLI and ground commands): instrument, inspect_s, standoff_m,
     return_altitude_m, pad_search_altitude_m, battery_return, navdata_timeout_s,
     localisation_lost_s, teacher_standoff_m, teacher_call_s. A teacher call (teacher_call.xml)
     pre-empts the stages while it runs, under the same guards; the stages then resume. One tree
     for both drones: mission/localisation.xml chooses by HasMapSource between the map's initialisation and guard and the map-less ones (pad fix,
     bounded dead reckoning on navdata odometry). -->
<root BTCPP_format="4" main_tree_to_execute="InspectInstrument">
  <include path="mission/stages.xml"/>
  <include path="mission/failsafe.xml"/>
  <include path="mission/localisation.xml"/>
  <include path="teacher_call.xml"/>

  <BehaviorTree ID="InspectInstrument">
    <Sequence name="inspection_mission">
      <Script code="failsafe_latched := false"/>
      <Timeout name="wait_for_navdata" msec="3000">
        <RetryUntilSuccessful num_attempts="-1">
          <NavdataAlive max_age="0.5"/>
        </RetryUntilSuccessful>
      </Timeout>
      <ReactiveFallback name="mission_or_failsafe">
        <ReactiveSequence name="guarded_mission">
          <ScriptCondition name="not_aborted" code="!failsafe_latched"/>
          <Inverter name="no_emergency_stop"><CommandRequested kind="emergency_stop"/></Inverter>
          <Inverter name="no_termination"><CommandRequested kind="flight_termination"/></Inverter>
          <NavdataAlive name="navdata_alive" max_age="{@navdata_timeout_s}"/>
          <SubTree ID="LocalisationHolds" name="localised"/>
          <BatteryAbove name="battery_for_mission" threshold="{@battery_return}"/>
          <GroundLinkAlive name="ground_link"/>
          <Inverter name="no_return_request"><CommandRequested kind="return_home"/></Inverter>
          <Inverter name="no_land_request"><CommandRequested kind="land"/></Inverter>
          <ReactiveFallback name="teacher_call_or_stages">
            <SubTree ID="TeacherCall"/>
            <SubTree ID="SixStages"/>
          </ReactiveFallback>
        </ReactiveSequence>
        <Sequence name="failsafe">
          <Script code="failsafe_latched := true"/>
          <SubTree ID="Failsafe"/>
          <AlwaysFailure name="mission_aborted"/>
        </Sequence>
      </ReactiveFallback>
    </Sequence>
  </BehaviorTree>
</root>
