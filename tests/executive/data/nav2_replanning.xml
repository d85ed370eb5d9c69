<!--
  Navigation with periodic replanning and layered recoveries, written in the style of Nav2's
  navigate_w_replanning_and_recovery tree (PipelineSequence, RecoveryNode, RateController,
  ComputePathToPose...). Written for the LabDrone tests; not a copy of the Nav2 file.
-->
<root BTCPP_format="4" main_tree_to_execute="ReplanAndRecover">
  <BehaviorTree ID="ReplanAndRecover">
    <RecoveryNode number_of_retries="4" name="NavigateRecovery">
      <PipelineSequence name="ReplanWhileFollowing">
        <PlannerSelector selected_planner="{planner}" default_planner="GridBased" topic_name="planner_selector"/>
        <RateController hz="2.0">
          <RecoveryNode number_of_retries="1" name="PlanRecovery">
            <ComputePathToPose goal="{goal}" path="{path}" planner_id="{planner}"/>
            <ClearEntireCostmap name="ClearGlobal" service_name="global_costmap/clear_entirely_global_costmap"/>
          </RecoveryNode>
        </RateController>
        <RecoveryNode number_of_retries="2" name="FollowRecovery">
          <FollowPath path="{path}" controller_id="FollowPath"/>
          <ClearEntireCostmap name="ClearLocal" service_name="local_costmap/clear_entirely_local_costmap"/>
        </RecoveryNode>
      </PipelineSequence>
      <ReactiveFallback name="RecoveryFallback">
        <GoalUpdated/>
        <RoundRobin name="RecoveryActions">
          <Sequence name="ClearBoth">
            <ClearEntireCostmap name="ClearLocalAgain" service_name="local_costmap/clear_entirely_local_costmap"/>
            <ClearEntireCostmap name="ClearGlobalAgain" service_name="global_costmap/clear_entirely_global_costmap"/>
          </Sequence>
          <Spin spin_dist="1.57"/>
          <Wait wait_duration="4.0"/>
          <BackUp backup_dist="0.25" backup_speed="0.05"/>
        </RoundRobin>
      </ReactiveFallback>
    </RecoveryNode>
  </BehaviorTree>
</root>
