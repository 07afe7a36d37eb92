<!-- The default scene: the robot on a table. World geoms here are the controller's environment
     obstacles; the object to grasp is added by the simulation and is unknown to the controller. -->
<mujoco model="table">
  <include file="gen3_two_finger_hand.xml"/>
  <!-- noslip: without its pass the soft friction cone let a held object creep out of the grasp
       (README, "A hold that holds"). -->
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
