<?xml version="1.0" encoding="UTF-8"?>
<!-- Test tree: take off and localise, then the teacher call of trees/teacher_call.xml (asked for
     by the test through the blackboard), then home and land on the pad. The Fig. 4.21 and
     face-lost tests fly it: what they check happens in the call. -->
<root BTCPP_format="4" main_tree_to_execute="TeacherCallOnly">
  <include path="../../../labdrone/trees/mission/stages.xml"/>
  <include path="../../../labdrone/trees/mission/localisation.xml"/>
  <include path="../../../labdrone/trees/teacher_call.xml"/>
  <BehaviorTree ID="TeacherCallOnly">
    <Sequence>
      <Timeout msec="3000">
        <RetryUntilSuccessful num_attempts="-1"><NavdataAlive max_age="0.5"/></RetryUntilSuccessful>
      </Timeout>
      <SetStage stage="INITIALISE"/>
      <TakeOff timeout="8"/>
      <SubTree ID="StartLocalisation"/>
      <SetStage stage="DETECT"/>
      <Fallback name="call_then_home">
        <SubTree ID="TeacherCall"/>
        <SubTree ID="ReturnAndLand"/>
      </Fallback>
    </Sequence>
  </BehaviorTree>
</root>
