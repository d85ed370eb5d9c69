<!-- In the style of the BehaviorTree.CPP tutorials (crossing a door, subtrees with remapping,
     scripts and pre/post conditions); written for the LabDrone tests. -->
<root BTCPP_format="4" main_tree_to_execute="EnterRoom">
  <BehaviorTree ID="EnterRoom">
    <Sequence>
      <Script code=" door_open := false; tries := 0 "/>
      <Fallback>
        <Inverter>
          <IsDoorClosed/>
        </Inverter>
        <SubTree ID="OpenTheDoor" _autoremap="true"/>
      </Fallback>
      <WalkThrough _skipIf="door_open == false" _onSuccess="inside := true"/>
      <SaySomething message="{@greeting}"/>
    </Sequence>
  </BehaviorTree>

  <BehaviorTree ID="OpenTheDoor">
    <Fallback>
      <RetryUntilSuccessful num_attempts="3">
        <Sequence>
          <Script code="tries += 1"/>
          <OpenDoor/>
        </Sequence>
      </RetryUntilSuccessful>
      <PickLock _failureIf="tries > 5"/>
      <SmashDoor/>
    </Fallback>
  </BehaviorTree>
</root>
