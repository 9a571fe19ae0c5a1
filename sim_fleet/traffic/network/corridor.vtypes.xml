<?xml version="1.0" encoding="UTF-8"?>
<!-- The vehicle classes of skyrelay's ground truth (lengths and widths in metres, the same as
     sim_fleet.trajectories.DEFAULT_DIMENSIONS_M). Dynamics are SUMO's Krauss defaults scaled
     for heavy vehicles; driver and lane-change parameters come from the scenario. Lane
     changes are continuous (the run sets their duration); the lcMaxSpeedLat* limits keep a
     slow vehicle from sliding sideways (lateral speed at most 0.3 x forward, 0 standing). -->
<routes>
    <vType id="car" vClass="passenger" length="4.5" width="1.8" minGap="2.5" accel="2.6"
           decel="4.5" maxSpeed="50.0" guiShape="passenger" lcMaxSpeedLatStanding="0" lcMaxSpeedLatFactor="0.3"/>
    <vType id="van" vClass="delivery" length="5.5" width="2.0" minGap="2.5" accel="2.2"
           decel="4.5" maxSpeed="40.0" guiShape="delivery" lcMaxSpeedLatStanding="0" lcMaxSpeedLatFactor="0.3"/>
    <vType id="truck" vClass="truck" length="11.0" width="2.5" minGap="3.0" accel="1.2"
           decel="4.0" maxSpeed="25.0" guiShape="truck" lcMaxSpeedLatStanding="0" lcMaxSpeedLatFactor="0.3"/>
    <vType id="bus" vClass="bus" length="12.0" width="2.55" minGap="3.0" accel="1.2"
           decel="4.0" maxSpeed="25.0" guiShape="bus" lcMaxSpeedLatStanding="0" lcMaxSpeedLatFactor="0.3"/>
</routes>
