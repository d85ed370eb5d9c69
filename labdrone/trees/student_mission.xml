<?xml version="1.0" encoding="UTF-8"?>
<!-- The inspection mission started by the student: the drone waits on the pad (stage IDLE) until a
     MISSION_START is taken (the web page's "Start", or a ground station's), then flies the guarded
     six stages of inspect_instrument.xml with the instrument and inspection time the start
     asked for. The request is consumed: one start, one inspection. -->
<root BTCPP_format="4" main_tree_to_execute="StudentMission">
  <include path="inspect_instrument.xml"/>

  <BehaviorTree ID="StudentMission">
    <Sequence name="student_mission">
      <RetryUntilSuccessful name="wait_for_start" num_attempts="-1">
        <CommandRequested name="start_requested" kind="mission_start" consume="true"/>
      </RetryUntilSuccessful>
      <SubTree ID="InspectInstrument"/>
    </Sequence>
  </BehaviorTree>
</root>
