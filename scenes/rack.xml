<!-- The table scene plus a rack like the paper's hardware study (Sec. IV-D): low side rails
     and a back rail around the object's place (x = 0.5, y = 0), so that a fingertip pressing
     hard enough for the sensor to read does not push a light object away. The rack is an
     environment obstacle the controller avoids; the object is still unknown to it. -->
<mujoco model="rack">
  <include file="table.xml"/>
  <default>
    <default class="rack">
      <geom type="box" rgba="0.35 0.35 0.38 1" contype="2" conaffinity="1"/>
    </default>
  </default>
  <worldbody>
    <geom name="rack_left" class="rack" size="0.07 0.005 0.0125" pos="0.5 0.055 0.0125"/>
    <geom name="rack_right" class="rack" size="0.07 0.005 0.0125" pos="0.5 -0.055 0.0125"/>
    <geom name="rack_back" class="rack" size="0.005 0.06 0.0125" pos="0.575 0 0.0125"/>
  </worldbody>
</mujoco>
