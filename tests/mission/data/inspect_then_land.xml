<?xml version="1.0" encoding="UTF-8"?>
<!-- Test tree: the mission's first three stages (take off and localise, find and localise the
     instrument, inspect it), then land where it is. The perturbation tests fly it: what they
     check happens during the inspection, and the return to the pad is tested elsewhere. -->
<root BTCPP_format="4" main_tree_to_execute="InspectThenLand">
  <include path="../../../labdrone/trees/mission/stages.xml"/>
  <BehaviorTree ID="InspectThenLand">
    <Sequence>
      <Timeout msec="3000">
        <RetryUntilSuccessful num_attempts="-1"><NavdataAlive max_age="0.5"/></RetryUntilSuccessful>
      </Timeout>
      <SetStage stage="INITIALISE"/>
      <TakeOff timeout="8"/>
      <InitialiseLocalisation low="1.0" high="1.7" timeout="60"/>
      <SetStage stage="DETECT"/>
      <SearchInstrument instrument="{@instrument}" distance="2.8"/>
      <LocaliseInstrument instrument="{@instrument}" samples="15"/>
      <ApproachInstrument instrument="{@instrument}" standoff="{@standoff_m}" tolerance="0.04" hold="1.0"/>
      <SetStage stage="INSPECT"/>
      <InspectInstrument instrument="{@instrument}" standoff="{@standoff_m}" duration="{@inspect_s}"/>
      <SetStage stage="LAND"/>
      <Land timeout="10"/>
    </Sequence>
  </BehaviorTree>
</root>
