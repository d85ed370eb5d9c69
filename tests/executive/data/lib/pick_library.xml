<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4">
  <BehaviorTree ID="PickPart">
    <Sequence>
      <Action ID="DetectPart" part="{part}" pose="{part_pose}"/>
      <Action ID="MoveArm" pose="{part_pose}"/>
      <Action ID="CloseGripper" force="{grasp_force}"/>
      <Script code="picked := true" _onSuccess="done := 1"/>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="DetectPart">
      <input_port name="part" type="std::string"/>
      <output_port name="pose" type="Pose3D"/>
    </Action>
    <Action ID="CloseGripper">
      <input_port name="force" type="double" default="10"/>
    </Action>
  </TreeNodesModel>
</root>
