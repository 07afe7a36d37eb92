<!-- The 6-DoF arm with the three-finger hand on the table of table.xml (the same world, options
     included: timestep, noslip, cone). -->
<mujoco model="arm6_table">
  <include file="arm6_three_finger_hand.xml"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="5"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light name="top" pos="0.5 0 1.5" dir="0 0 -1"/>
    <geom name="table" type="box" size="0.6 0.6 0.02" pos="0.45 0 -0.02" contype="2" conaffinity="1"
          rgba="0.55 0.42 0.3 1"/>
  </worldbody>
</mujoco>
