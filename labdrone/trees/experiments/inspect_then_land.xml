<?xml version="1.0" encoding="UTF-8"?>
<!-- The experiments' tree (labdrone experiment): the mission's first three stages (take off and
     localise, find and place the instrument, inspect it), then land where the drone is. What the
     thesis' experiments of §3.8.1 and §3.8.3 look at happens during the inspection; the return to
     the pad is the `full` experiment's (trees/inspect_instrument.xml). With or without a map
     source (mission/localisation.xml chooses). -->
<root BTCPP_format="4" main_tree_to_execute="InspectThenLand">
  <include path="../mission/localisation.xml"/>
  <BehaviorTree ID="InspectThenLand">
    <Sequence>
      <Timeout msec="3000">
        <RetryUntilSuccessful num_attempts="-1"><NavdataAlive max_age="0.5"/></RetryUntilSuccessful>
      </Timeout>
      <SetStage stage="INITIALISE"/>
      <TakeOff timeout="8"/>
      <SubTree ID="StartLocalisation"/>
      <SetStage stage="DETECT"/>
      <SearchInstrument instrument="{@instrument}" distance="2.8"/>
      <SubTree ID="PlaceInstrumentLandmark"/>
      <ApproachInstrument instrument="{@instrument}" standoff="{@standoff_m}" tolerance="0.04" hold="1.0"/>
      <SetStage stage="INSPECT"/>
      <InspectInstrument instrument="{@instrument}" standoff="{@standoff_m}" duration="{@inspect_s}"/>
      <SetStage stage="LAND"/>
      <Land timeout="10"/>
    </Sequence>
  </BehaviorTree>
</root>
