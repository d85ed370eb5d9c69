<?xml version="1.0" encoding="UTF-8"?>
<!-- The teacher call (thesis §4.7): a reactive branch the inspection mission ticks before its
     stages (inspect_instrument.xml). While nobody asks for a call it fails at once and the
     mission goes on. A call asked by the ground (MAV_CMD_USER_2 param1 = 1: ground_call_teacher),
     by the intervention policy (sustained confusion) or by the student (their own request), both
     intervention_call_teacher, pre-empts the mission as soon as its stage allows (DETECT, INSPECT,
     GO_HOME, FIND_PAD): stage TEACHER_CALL, fly to the teacher's area from the lab description,
     find the face (heading sweep, face detector on the front camera), place it as a landmark,
     then servo on it at {@teacher_standoff_m}, following the teacher, for {@teacher_call_s}.
     The call ends when that time is held, when the ground releases it (USER_2 param1 = 0:
     ground_release_teacher), or when a step fails (no teacher in the lab, no face found, the face
     lost for the hold's lost_timeout); ending it takes the requests off the blackboard, the branch
     fails again and the mission resumes where it was pre-empted (its stages restart their step).
     The failsafe guards of the mission stand before this branch: every failsafe pre-empts a call. -->
<root BTCPP_format="4">
  <BehaviorTree ID="TeacherCall">
    <ReactiveSequence name="teacher_call">
      <Fallback name="call_asked">
        <CommandRequested name="ground_asks" kind="call_teacher"/>
        <InterventionRequested name="policy_asks" kind="call_teacher"/>
      </Fallback>
      <Inverter name="not_released"><CommandRequested kind="release_teacher"/></Inverter>
      <TeacherCallAllowed name="stage_allows_a_call"/>
      <ForceFailure name="then_resume_the_mission">
        <Sequence name="call">
          <StartTeacherCall/>
          <FlyToTeacher distance="1.5"/>
          <FindTeacherFace sweep_deg="40" step_deg="20" confirm="3" samples="10"/>
          <HoldOnTeacher standoff="{@teacher_standoff_m}" duration="{@teacher_call_s}" lost_hold="1.5"
                         search_deg="25" lost_timeout="10"/>
        </Sequence>
      </ForceFailure>
    </ReactiveSequence>
  </BehaviorTree>
</root>
