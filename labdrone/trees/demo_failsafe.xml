<?xml version="1.0" encoding="UTF-8"?>
<!-- Failsafe pattern: the mission runs only while the battery and the navdata link are healthy;
     when either check fails the running mission is halted and the drone lands. The abort is
     latched (aborted := true): a link that comes back must not restart the mission and take off
     again. The tree then reports FAILURE (mission not completed, drone on the ground). -->
<root BTCPP_format="4" main_tree_to_execute="FailsafeDemo">
  <BehaviorTree ID="FailsafeDemo">
    <SubTree ID="GuardedHover" min_battery="0.25" hover_s="5"/>
  </BehaviorTree>

  <!-- Parameters: min_battery (fraction), hover_s (s). To run it alone, give the CLI the tree ID
       GuardedHover and both entries (see "labdrone run -h": options tree and set). -->
  <BehaviorTree ID="GuardedHover">
    <Sequence>
      <Script code="aborted := false"/>
      <!-- the link is judged only once it has delivered: the first packet takes a few ms -->
      <Timeout name="wait_for_link" msec="3000">
        <RetryUntilSuccessful num_attempts="-1">
          <NavdataAlive max_age="0.5"/>
        </RetryUntilSuccessful>
      </Timeout>
      <ReactiveFallback name="mission_or_failsafe">
        <ReactiveSequence name="guarded_mission">
          <ScriptCondition name="not_aborted" code="!aborted"/>
          <BatteryAbove name="battery_ok" threshold="{min_battery}"/>
          <NavdataAlive name="link_ok" max_age="0.5"/>
          <Sequence name="mission">
            <TakeOff/>
            <Hover duration="{hover_s}"/>
            <Land/>
          </Sequence>
        </ReactiveSequence>
        <ForceFailure name="failsafe">
          <Sequence>
            <Script code="aborted := true"/>
            <Land name="failsafe_land"/>
          </Sequence>
        </ForceFailure>
      </ReactiveFallback>
    </Sequence>
  </BehaviorTree>
</root>
