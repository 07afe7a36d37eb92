<!--
  A 7-DoF arm with Kinova Gen3 kinematics carrying an 8-DoF two-finger hand (MCR, MCP, PIP, DIP per
  finger) with spherical tactile fingertips of radius 0.010 m: the platform of the paper's case study.
  Read by MuJoCo (through the scene files that include it) and by Pinocchio, so: the robot is the
  first top-level body with an identity pose, no <frame> elements, an explicit <inertial> on every body.
  Collision geoms are class "collision" (group 3), visual geoms class "visual" (group 2).
  Flexion joints turn about -z so that positive angles close both fingers; the right finger's base
  is turned 180 deg about x, so in both finger frames x points along the finger and -y faces the
  other finger.
-->
<mujoco model="gen3_two_finger_hand">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="robot">
      <geom contype="1" conaffinity="2"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0"/>
      </default>
      <default class="large_joint">
        <joint armature="0.1" damping="1.0"/>
        <position kp="1500" kv="60" forcerange="-105 105"/>
      </default>
      <default class="small_joint">
        <joint armature="0.05" damping="0.5"/>
        <position kp="600" kv="20" forcerange="-52 52"/>
      </default>
      <!-- The fingers' dry friction as a stiff constraint: soft, it let the joints creep under a
           held object's weight (README, "A hold that holds"). -->
      <default class="finger_joint">
        <joint armature="0.0022" damping="0.1" frictionloss="0.04" solreffriction="0.002 1"
               solimpfriction="0.99 0.999 0.001"/>
        <position kp="6" kv="0.1" forcerange="-4 4"/>
      </default>
      <default class="tip">
        <geom type="sphere" size="0.010" group="3" density="0" condim="6" friction="1 0.02 0.0001"
              solref="0.005 1" rgba="0.95 0.8 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="robot" gravcomp="1">
      <inertial pos="-0.000648 -0.000166 0.084487" mass="1.697" diaginertia="0.00462 0.00449 0.00208"/>
      <geom name="base_collision" class="collision" type="cylinder" size="0.05 0.075" pos="0 0 0.075"/>
      <geom class="visual" type="cylinder" size="0.05 0.075" pos="0 0 0.075" rgba="0.25 0.25 0.28 1"/>
      <body name="shoulder_link" pos="0 0 0.15643" quat="0 1 0 0" gravcomp="1">
        <inertial pos="-2.3e-05 -0.010364 -0.07336" mass="1.3773" diaginertia="0.00489 0.00457 0.00135"/>
        <joint name="joint_1" class="large_joint"/>
        <geom name="shoulder_collision" class="collision" type="capsule" size="0.045" fromto="0 0 -0.02 0 0.005 -0.128"/>
        <geom class="visual" type="capsule" size="0.045" fromto="0 0 -0.02 0 0.005 -0.128" rgba="0.75 0.75 0.78 1"/>
        <body name="half_arm_1_link" pos="0 0.005375 -0.12838" quat="1 1 0 0" gravcomp="1">
          <inertial pos="-4.4e-05 -0.09958 -0.013278" mass="1.1636" diaginertia="0.0113 0.0111 0.00103"/>
          <joint name="joint_2" class="large_joint" range="-2.24 2.24"/>
          <geom name="half_arm_1_collision" class="collision" type="capsule" size="0.045" fromto="0 -0.03 0 0 -0.21 -0.006"/>
          <geom class="visual" type="capsule" size="0.045" fromto="0 -0.03 0 0 -0.21 -0.006" rgba="0.75 0.75 0.78 1"/>
          <body name="half_arm_2_link" pos="0 -0.21038 -0.006375" quat="1 -1 0 0" gravcomp="1">
            <inertial pos="-4.4e-05 -0.006641 -0.117892" mass="1.1636" diaginertia="0.0112 0.0109 0.00101"/>
            <joint name="joint_3" class="large_joint"/>
            <geom name="half_arm_2_collision" class="collision" type="capsule" size="0.042" fromto="0 0 -0.03 0 0.006 -0.21"/>
            <geom class="visual" type="capsule" size="0.042" fromto="0 0 -0.03 0 0.006 -0.21" rgba="0.75 0.75 0.78 1"/>
            <body name="forearm_link" pos="0 0.006375 -0.21038" quat="1 1 0 0" gravcomp="1">
              <inertial pos="-1.8e-05 -0.075478 -0.015006" mass="0.9302" diaginertia="0.00835 0.00815 0.0006"/>
              <joint name="joint_4" class="large_joint" range="-2.57 2.57"/>
              <geom name="forearm_collision" class="collision" type="capsule" size="0.04" fromto="0 -0.03 0 0 -0.208 -0.006"/>
              <geom class="visual" type="capsule" size="0.04" fromto="0 -0.03 0 0 -0.208 -0.006" rgba="0.75 0.75 0.78 1"/>
              <body name="spherical_wrist_1_link" pos="0 -0.20843 -0.006375" quat="1 -1 0 0" gravcomp="1">
                <inertial pos="1e-06 -0.009432 -0.063883" mass="0.6781" diaginertia="0.00166 0.0016 0.000347"/>
                <joint name="joint_5" class="small_joint"/>
                <geom name="wrist_1_collision" class="collision" type="capsule" size="0.036" fromto="0 0 -0.025 0 0 -0.106"/>
                <geom class="visual" type="capsule" size="0.036" fromto="0 0 -0.025 0 0 -0.106" rgba="0.75 0.75 0.78 1"/>
                <body name="spherical_wrist_2_link" pos="0 0.00017505 -0.10593" quat="1 1 0 0" gravcomp="1">
                  <inertial pos="1e-06 -0.045483 -0.00965" mass="0.6781" diaginertia="0.0017 0.00164 0.00035"/>
                  <joint name="joint_6" class="small_joint" range="-2.09 2.09"/>
                  <geom name="wrist_2_collision" class="collision" type="capsule" size="0.036" fromto="0 -0.025 0 0 -0.106 0"/>
                  <geom class="visual" type="capsule" size="0.036" fromto="0 -0.025 0 0 -0.106 0" rgba="0.75 0.75 0.78 1"/>
                  <body name="bracelet_link" pos="0 -0.10593 -0.00017505" quat="1 -1 0 0" gravcomp="1">
                    <inertial pos="0.000281 0.011402 -0.029798" mass="0.5" diaginertia="0.00066 0.00059 0.00032"/>
                    <joint name="joint_7" class="small_joint"/>
                    <geom name="bracelet_collision" class="collision" type="cylinder" size="0.04 0.028" pos="0 0 -0.033"/>
                    <geom class="visual" type="cylinder" size="0.04 0.028" pos="0 0 -0.033" rgba="0.25 0.25 0.28 1"/>
                    <!-- Palm frame: at the tool flange (0.061525 along -z), x out of the palm toward the fingers. -->
                    <body name="palm" pos="0 0 -0.061525" quat="0 0.70710678 0 -0.70710678" gravcomp="1">
                      <inertial pos="0.045 0 -0.01" mass="0.8" diaginertia="0.0016 0.0012 0.0012"/>
                      <geom name="palm_collision" class="collision" type="box" size="0.04 0.075 0.035" pos="0.05 0 -0.012"/>
                      <geom class="visual" type="box" size="0.04 0.075 0.035" pos="0.05 0 -0.012" rgba="0.3 0.3 0.33 1"/>
                      <site name="palm_site" pos="0.097 0 -0.0236"/>

                      <body name="left_mcr" pos="0.097 0.0565 -0.0236" gravcomp="1">
                        <inertial pos="0.009 0 0" mass="0.011" diaginertia="1e-6 1e-6 1e-6"/>
                        <joint name="left_mcr" class="finger_joint" axis="0 1 0" range="-1 1"/>
                        <geom name="left_mcr_collision" class="collision" type="capsule" size="0.011" fromto="0 0 0 0.0185 0 0"/>
                        <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0.0185 0 0" rgba="0.2 0.2 0.22 1"/>
                        <body name="left_mcp" pos="0.0185 0 0" gravcomp="1">
                          <inertial pos="0.025 0 0" mass="0.011" diaginertia="1e-6 3e-6 3e-6"/>
                          <joint name="left_mcp" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                          <geom name="left_mcp_collision" class="collision" type="capsule" size="0.011" fromto="0.008 0 0 0.042 0 0"/>
                          <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0.05 0 0" rgba="0.55 0.55 0.6 1"/>
                          <body name="left_pip" pos="0.05 0 0" gravcomp="1">
                            <inertial pos="0.02 0 0" mass="0.011" diaginertia="1e-6 2e-6 2e-6"/>
                            <joint name="left_pip" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                            <geom name="left_pip_collision" class="collision" type="capsule" size="0.010" fromto="0.008 0 0 0.032 0 0"/>
                            <geom class="visual" type="capsule" size="0.010" fromto="0 0 0 0.04 0 0" rgba="0.55 0.55 0.6 1"/>
                            <body name="left_dip" pos="0.04 0 0" gravcomp="1">
                              <inertial pos="0.025 0 0" mass="0.027" diaginertia="2e-6 4e-6 4e-6"/>
                              <joint name="left_dip" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                              <geom name="left_dip_collision" class="collision" type="capsule" size="0.009" fromto="0.008 0 0 0.018 0 0"/>
                              <geom class="visual" type="capsule" size="0.009" fromto="0 0 0 0.025 0 0" rgba="0.55 0.55 0.6 1"/>
                              <geom name="left_tip" class="tip" pos="0.0325 0 0"/>
                              <site name="left_tip_centre" pos="0.0325 0 0"/>
                              <site name="left_tip_reference" pos="0.039571 -0.0070711 0"/>
                            </body>
                          </body>
                        </body>
                      </body>

                      <body name="right_mcr" pos="0.097 -0.0565 -0.0236" quat="0 1 0 0" gravcomp="1">
                        <inertial pos="0.009 0 0" mass="0.011" diaginertia="1e-6 1e-6 1e-6"/>
                        <joint name="right_mcr" class="finger_joint" axis="0 1 0" range="-1 1"/>
                        <geom name="right_mcr_collision" class="collision" type="capsule" size="0.011" fromto="0 0 0 0.0185 0 0"/>
                        <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0.0185 0 0" rgba="0.2 0.2 0.22 1"/>
                        <body name="right_mcp" pos="0.0185 0 0" gravcomp="1">
                          <inertial pos="0.025 0 0" mass="0.011" diaginertia="1e-6 3e-6 3e-6"/>
                          <joint name="right_mcp" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                          <geom name="right_mcp_collision" class="collision" type="capsule" size="0.011" fromto="0.008 0 0 0.042 0 0"/>
                          <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0.05 0 0" rgba="0.55 0.55 0.6 1"/>
                          <body name="right_pip" pos="0.05 0 0" gravcomp="1">
                            <inertial pos="0.02 0 0" mass="0.011" diaginertia="1e-6 2e-6 2e-6"/>
                            <joint name="right_pip" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                            <geom name="right_pip_collision" class="collision" type="capsule" size="0.010" fromto="0.008 0 0 0.032 0 0"/>
                            <geom class="visual" type="capsule" size="0.010" fromto="0 0 0 0.04 0 0" rgba="0.55 0.55 0.6 1"/>
                            <body name="right_dip" pos="0.04 0 0" gravcomp="1">
                              <inertial pos="0.025 0 0" mass="0.027" diaginertia="2e-6 4e-6 4e-6"/>
                              <joint name="right_dip" class="finger_joint" axis="0 0 -1" range="-1.5708 1.5708"/>
                              <geom name="right_dip_collision" class="collision" type="capsule" size="0.009" fromto="0.008 0 0 0.018 0 0"/>
                              <geom class="visual" type="capsule" size="0.009" fromto="0 0 0 0.025 0 0" rgba="0.55 0.55 0.6 1"/>
                              <geom name="right_tip" class="tip" pos="0.0325 0 0"/>
                              <site name="right_tip_centre" pos="0.0325 0 0"/>
                              <site name="right_tip_reference" pos="0.039571 -0.0070711 0"/>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint_1" joint="joint_1" class="large_joint"/>
    <position name="joint_2" joint="joint_2" class="large_joint"/>
    <position name="joint_3" joint="joint_3" class="large_joint"/>
    <position name="joint_4" joint="joint_4" class="large_joint"/>
    <position name="joint_5" joint="joint_5" class="small_joint"/>
    <position name="joint_6" joint="joint_6" class="small_joint"/>
    <position name="joint_7" joint="joint_7" class="small_joint"/>
    <position name="left_mcr" joint="left_mcr" class="finger_joint"/>
    <position name="left_mcp" joint="left_mcp" class="finger_joint"/>
    <position name="left_pip" joint="left_pip" class="finger_joint"/>
    <position name="left_dip" joint="left_dip" class="finger_joint"/>
    <position name="right_mcr" joint="right_mcr" class="finger_joint"/>
    <position name="right_mcp" joint="right_mcp" class="finger_joint"/>
    <position name="right_pip" joint="right_pip" class="finger_joint"/>
    <position name="right_dip" joint="right_dip" class="finger_joint"/>
  </actuator>
</mujoco>
