<?xml version="1.0" encoding="UTF-8"?>
<!-- skyrelay corridor, ground ENU metres (built with offset normalisation off, so SUMO's frame
     is the ground frame). The main road runs along y=0 from x=-150 to x=650 (the drones cover
     0..500); a side road joins from the north at x=370. All three nodes with signals run
     them only in the scenarios that ask (switched off otherwise): the junction's, and the
     downstream bottlenecks sig_e (stops eastbound traffic at x=560) and sig_w (westbound,
     at x=-60). -->
<nodes>
    <node id="west" x="-150.0" y="0.0" type="priority"/>
    <node id="sig_w" x="-60.0" y="0.0" type="traffic_light"/>
    <node id="junction" x="370.0" y="0.0" type="traffic_light"/>
    <node id="sig_e" x="560.0" y="0.0" type="traffic_light"/>
    <node id="east" x="650.0" y="0.0" type="priority"/>
    <node id="north" x="370.0" y="200.0" type="priority"/>
</nodes>
