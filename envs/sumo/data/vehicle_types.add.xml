<!-- The vehicle types of LaneChangeSumo-v0: SUMO's default passenger car with each of its lane-change models. The
     env draws each vehicle's speed factor from its own generator (speedDev 0 here) and sets the dawdling (sigma)
     from its config, so that SUMO's random generator, which a saved state does not restore, is not used by default. -->
<additional>
    <vType id="LC2013" laneChangeModel="LC2013" speedDev="0" sigma="0"/>
    <vType id="SL2015" laneChangeModel="SL2015" speedDev="0" sigma="0"/>
</additional>
