<?xml version="1.0" encoding="UTF-8"?>
<!-- Demo mission: wait for navdata, check the battery, take off, hover a few seconds, land.
     Flies the default drone on the simulated clock in well under a second of wall time. -->
<root BTCPP_format="4" main_tree_to_execute="Demo">
  <BehaviorTree ID="Demo">
    <Sequence name="demo_flight">
      <Timeout name="wait_for_link" msec="3000">
        <RetryUntilSuccessful num_attempts="-1">
          <NavdataAlive max_age="0.5"/>
        </RetryUntilSuccessful>
      </Timeout>
      <BatteryAbove threshold="0.3"/>
      <Timeout msec="10000">
        <TakeOff timeout="8"/>
      </Timeout>
      <SubTree ID="HoldPosition" duration="3"/>
      <Land timeout="10"/>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="HoldPosition">
    <Sequence name="hold">
      <Script code="hovered := 0"/>
      <ReactiveSequence name="hover_while_healthy">
        <NavdataAlive max_age="0.5"/>
        <BatteryAbove threshold="0.2"/>
        <Hover duration="{duration}" _onSuccess="hovered := 1"/>
      </ReactiveSequence>
    </Sequence>
  </BehaviorTree>
</root>
