<?xml version="1.0" encoding="UTF-8"?>
<!-- The six stages of the inspection (thesis §3.8.2) and the return to the pad they share with
     the failsafe. Parameters come from the root blackboard ({@key}). -->
<root BTCPP_format="4">
  <BehaviorTree ID="SixStages">
    <Sequence name="six_stages">
      <!-- 1. take off and initialise the localisation: the scale manoeuvre with a map source,
           the pad fix without (mission/localisation.xml) -->
      <SetStage stage="INITIALISE"/>
      <TakeOff timeout="8"/>
      <SubTree ID="StartLocalisation"/>
      <!-- 2. find the instrument, place it in the world -->
      <SetStage stage="DETECT"/>
      <SearchInstrument instrument="{@instrument}" distance="2.8" sweep_deg="60" step_deg="20"/>
      <SubTree ID="PlaceInstrumentLandmark"/>
      <ApproachInstrument instrument="{@instrument}" standoff="{@standoff_m}" tolerance="0.04" hold="1.0"/>
      <!-- 3. inspect: hold it centred -->
      <SetStage stage="INSPECT"/>
      <InspectInstrument instrument="{@instrument}" standoff="{@standoff_m}" duration="{@inspect_s}"/>
      <!-- 4.-6. home, pad, land; without a map source first back away from the instrument while
           its homography localises (mission/localisation.xml) -->
      <SubTree ID="DepartInstrument"/>
      <SubTree ID="ReturnAndLand"/>
    </Sequence>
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
