<?xml version="1.0" encoding="UTF-8"?>
<!-- A Groot2-style project file: several trees, no main_tree_to_execute, explicit node syntax for
     the custom nodes, _description attributes, an included library and a TreeNodesModel. -->
<root BTCPP_format="4">
  <include path="lib/pick_library.xml"/>
  <BehaviorTree ID="MainTree" _description="Pick the part from the tray and place it in the bin">
    <Sequence>
      <Script code="attempts := 0; picked := false"/>
      <Condition ID="IsGripperReady" name="gripper_ready"/>
      <RetryUntilSuccessful num_attempts="3">
        <Sequence name="try_pick">
          <Script code="attempts += 1"/>
          <SubTree ID="PickPart" part="{target_part}" _autoremap="false" grasp_force="12.5"/>
        </Sequence>
      </RetryUntilSuccessful>
      <Action ID="MoveArm" pose="{bin_pose}" speed="0.4" name="move_to_bin"/>
      <Action ID="OpenGripper"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Homing">
    <ReactiveSequence>
      <Inverter>
        <Condition ID="IsEmergencyStop"/>
      </Inverter>
      <Action ID="MoveArm" pose="home" speed="0.2"/>
    </ReactiveSequence>
  </BehaviorTree>
  <TreeNodesModel>
    <Condition ID="IsGripperReady"/>
    <Condition ID="IsEmergencyStop"/>
    <Action ID="MoveArm">
      <input_port name="pose" type="std::string">target pose name or {key}</input_port>
      <input_port name="speed" type="double" default="0.3">fraction of the maximum speed</input_port>
    </Action>
    <Action ID="OpenGripper"/>
    <SubTree ID="PickPart">
      <input_port name="part"/>
      <input_port name="grasp_force" type="double"/>
    </SubTree>
  </TreeNodesModel>
</root>
