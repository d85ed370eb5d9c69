<?xml version="1.0" encoding="UTF-8"?>
<!-- What the inspection does when a guard fails, most urgent first:
     emergency (ground command) -> motors off; navdata silent -> land at once; localisation lost
     entirely (with a map source: no pose source for localisation_lost_s; without: odometry only
     for longer than max_dead_reckoning_s, mission/localisation.xml) -> land in place; low battery, lost ground link or a return request -> home and land
     on the pad (in place if the pad cannot be reached); a land request -> land; a mission step that
     failed -> land where it is. -->
<root BTCPP_format="4">
  <BehaviorTree ID="Failsafe">
    <Fallback name="failsafe_choice">
      <Sequence name="emergency">
        <Fallback>
          <CommandRequested kind="emergency_stop"/>
          <CommandRequested kind="flight_termination"/>
        </Fallback>
        <SetFailsafe reason="emergency"/>
        <MotorsOff/>
      </Sequence>
      <Sequence name="navdata_silent">
        <Inverter><NavdataAlive max_age="{@navdata_timeout_s}"/></Inverter>
        <SetFailsafe reason="navdata_silent"/>
        <ForceSuccess><Land name="land_now" timeout="10"/></ForceSuccess>
      </Sequence>
      <Sequence name="localisation_lost">
        <Inverter><SubTree ID="LocalisationHolds"/></Inverter>
        <SetFailsafe reason="localisation_lost"/>
        <Land name="land_in_place" timeout="10"/>
      </Sequence>
      <Sequence name="return_home">
        <Fallback name="why_return">
          <Sequence>
            <Inverter><BatteryAbove threshold="{@battery_return}"/></Inverter>
            <SetFailsafe reason="low_battery"/>
          </Sequence>
          <Sequence>
            <Inverter><GroundLinkAlive/></Inverter>
            <SetFailsafe reason="ground_link_lost"/>
          </Sequence>
          <Sequence>
            <CommandRequested kind="return_home"/>
            <SetFailsafe reason="return_home"/>
          </Sequence>
        </Fallback>
        <Fallback name="pad_or_in_place">
          <SubTree ID="ReturnAndLand"/>
          <Land name="land_where_it_is" timeout="10"/>
        </Fallback>
      </Sequence>
      <Sequence name="land_requested">
        <CommandRequested kind="land"/>
        <SetFailsafe reason="land"/>
        <Land name="land_on_request" timeout="10"/>
      </Sequence>
      <Sequence name="stage_failed">
        <SetFailsafe reason="stage_failed"/>
        <Land name="land_after_failure" timeout="10"/>
      </Sequence>
    </Fallback>
  </BehaviorTree>
</root>
