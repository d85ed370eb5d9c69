<?xml version="1.0" encoding="UTF-8"?>
<!-- The six stages of the inspection (thesis §3.8.2) and the return to the pad they share with
     the failsafe. Parameters come from the root blackboard ({@key}). -->
<root BTCPP_format="4">
  <BehaviorTree ID="SixStages">
    <!-- Resumable: a teacher call (teacher_call.xml) halts the stages and later ticks them again.
         The steps already done are not repeated (SequenceWithMemory keeps its place over a halt);
         the step that was running restarts cleanly from its first child, stage marker included:
         the search and the placement of the instrument, the approach, then the inspection, which
         keeps the time it has already seen the instrument centred (InspectInstrument). -->
    <SequenceWithMemory name="six_stages">
      <!-- 1. take off and initialise the localisation: the scale manoeuvre with a map source,
           the pad fix without (mission/localisation.xml) -->
      <Sequence name="initialise">
        <SetStage stage="INITIALISE"/>
        <TakeOff timeout="8"/>
        <SubTree ID="StartLocalisation"/>
      </Sequence>
      <!-- 2. find the instrument, place it in the world; 3. inspect: hold it centred -->
      <Sequence name="detect_and_inspect">
        <SetStage stage="DETECT"/>
        <SearchInstrument instrument="{@instrument}" distance="2.8" sweep_deg="60" step_deg="20"/>
        <SubTree ID="PlaceInstrumentLandmark"/>
        <ApproachInstrument instrument="{@instrument}" standoff="{@standoff_m}" tolerance="0.04" hold="1.0"/>
        <SetStage stage="INSPECT"/>
        <InspectInstrument instrument="{@instrument}" standoff="{@standoff_m}" duration="{@inspect_s}"/>
      </Sequence>
      <!-- 4.-6. home, pad, land; without a map source first back away from the instrument while
           its homography localises (mission/localisation.xml) -->
      <SubTree ID="DepartInstrument"/>
      <SubTree ID="ReturnAndLand"/>
    </SequenceWithMemory>
  </BehaviorTree>

  <BehaviorTree ID="ReturnAndLand">
    <Sequence name="return_and_land">
      <SetStage stage="GO_HOME"/>
      <GoHome altitude="{@return_altitude_m}"/>
      <SetStage stage="FIND_PAD"/>
      <FindPad confirm="3" timeout="15"/>
      <AlignOverPad name="align_high" altitude="{@pad_search_altitude_m}" tolerance="0.10" hold="0.5"/>
      <AlignOverPad name="align_low" altitude="0.55" tolerance="0.03" hold="0.3" max_speed="0.06" timeout="25"/>
      <SetStage stage="LAND"/>
      <Land timeout="10"/>
    </Sequence>
  </BehaviorTree>
</root>
