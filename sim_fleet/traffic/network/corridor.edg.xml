<?xml version="1.0" encoding="UTF-8"?>
<!-- Two 3.5 m lanes per direction on the main road, one per direction on the side road. With
     an opposite edge, SUMO lays each edge's lanes to the right of the node line: eastbound
     lanes are centred at y=-5.25 (index 0, rightmost) and y=-1.75, westbound at y=+5.25 and
     +1.75. Speeds are defaults: each scenario sets the main road's limit at run time. -->
<edges>
    <edge id="eb0" from="west" to="sig_w" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="eb1" from="sig_w" to="junction" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="eb2" from="junction" to="sig_e" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="eb3" from="sig_e" to="east" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="wb0" from="east" to="sig_e" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="wb1" from="sig_e" to="junction" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="wb2" from="junction" to="sig_w" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="wb3" from="sig_w" to="west" priority="3" numLanes="2" width="3.5" speed="13.89"/>
    <edge id="side_in" from="north" to="junction" priority="1" numLanes="1" width="3.5"
          speed="8.33"/>
    <edge id="side_out" from="junction" to="north" priority="1" numLanes="1" width="3.5"
          speed="8.33"/>
</edges>
