<?xml version="1.0" encoding="UTF-8"?>
<!-- Demo mission: take off, hover a few seconds, land. Runs against the stub drone (the default
     until the simulator lands) in about a second of wall time on the simulated clock. -->
<root BTCPP_format="4" main_tree_to_execute="Demo">
  <BehaviorTree ID="Demo">
    <Sequence name="demo_flight">
      <ReactiveSequence name="preflight_checks">
        <NavdataAlive max_age="0.5"/>
        <BatteryAbove threshold="0.3"/>
      </ReactiveSequence>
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
        <BatteryAbove threshold="0.2"/>
        <Hover duration="{duration}" _onSuccess="hovered := 1"/>
      </ReactiveSequence>
    </Sequence>
  </BehaviorTree>
</root>
