<?xml version="1.0" encoding="UTF-8"?>
<!-- How the mission localises, with or without a map source (one tree for both drones).

     With a map source (the simulator's SLAM sensor model) stage 1 is the scale manoeuvre and the
     world source carries the pose between landmarks; the localisation is lost when no pose source
     has corrected the EKF for {@localisation_lost_s}.
     Without one (the real AR.Drone 2.0, or [sim.slam] enabled = false) the pad's homography gives
     the metric fix after take-off (the pad centre is the world origin) and navdata odometry
     carries the pose between landmark fixes for at most [mission] max_dead_reckoning_s
     (DeadReckoningBounded's max_s="0": the lab's value). -->
<root BTCPP_format="4">
  <BehaviorTree ID="StartLocalisation">
    <IfThenElse name="start_localisation">
      <HasMapSource/>
      <InitialiseLocalisation low="1.0" high="1.7" timeout="60"/>
      <PadFix altitude="1.3" confirm="10" timeout="15"/>
    </IfThenElse>
  </BehaviorTree>

  <BehaviorTree ID="PlaceInstrumentLandmark">
    <IfThenElse name="place_instrument">
      <HasMapSource/>
      <LocaliseInstrument instrument="{@instrument}" samples="15"/>
      <PlaceInstrument instrument="{@instrument}" samples="15" max_offset="0.6" max_angle="10"/>
    </IfThenElse>
  </BehaviorTree>

  <BehaviorTree ID="DepartInstrument">
    <IfThenElse name="depart_instrument">
      <HasMapSource/>
      <AlwaysSuccess name="world_source_carries_home"/>
      <LeaveInstrument instrument="{@instrument}" distance="2.6"/>
    </IfThenElse>
  </BehaviorTree>

  <BehaviorTree ID="LocalisationHolds">
    <IfThenElse name="localisation_holds">
      <HasMapSource/>
      <LocalisationAlive max_lost="{@localisation_lost_s}"/>
      <DeadReckoningBounded max_s="0"/>
    </IfThenElse>
  </BehaviorTree>
</root>
