<!--
  A 6-DoF arm (shoulder pan, shoulder lift, elbow, wrist pitch, wrist yaw, tool roll; 0.40 m and
  0.36 m links) carrying a three-finger hand: a thumb on one side of the palm against a pair of
  fingers on the other, each finger an abduction and two flexions, with spherical tactile
  fingertips of radius 0.010 m. Primitive geoms and explicit inertials throughout, written to the
  README's Scenes rules: the robot is the first top-level body with an identity pose, no <frame>
  elements, an explicit <inertial> on every body. Actuators are named servo_* (each joint's is
  found by the joint it drives). In every finger frame z runs along the finger, -y faces the other
  side of the hand and positive flexion closes; the pair's bases are turned 180 deg about z.
-->
<mujoco model="arm6_three_finger_hand">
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
        <position kp="1500" kv="60" forcerange="-150 150"/>
      </default>
      <default class="small_joint">
        <joint armature="0.05" damping="0.5"/>
        <position kp="600" kv="20" forcerange="-52 52"/>
      </default>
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
    <body name="arm_base" childclass="robot" gravcomp="1">
      <inertial pos="0 0 0.05" mass="2.0" diaginertia="0.004 0.004 0.003"/>
      <geom name="arm_base_collision" class="collision" type="cylinder" size="0.06 0.05" pos="0 0 0.05"/>
      <geom class="visual" type="cylinder" size="0.06 0.05" pos="0 0 0.05" rgba="0.25 0.25 0.28 1"/>
      <body name="shoulder" pos="0 0 0.1" gravcomp="1">
        <inertial pos="0 0 0.045" mass="1.5" diaginertia="0.003 0.003 0.002"/>
        <joint name="shoulder_pan" class="large_joint" axis="0 0 1" range="-3.1 3.1"/>
        <geom name="shoulder_collision" class="collision" type="capsule" size="0.05" fromto="0 0 0 0 0 0.06"/>
        <geom class="visual" type="capsule" size="0.05" fromto="0 0 0 0 0 0.06" rgba="0.7 0.72 0.75 1"/>
        <body name="upper_arm" pos="0 0 0.09" gravcomp="1">
          <inertial pos="0 0 0.2" mass="3.0" diaginertia="0.045 0.045 0.004"/>
          <joint name="shoulder_lift" class="large_joint" axis="0 1 0" range="-2.5 2.5"/>
          <geom name="upper_arm_collision" class="collision" type="capsule" size="0.045" fromto="0 0 0.06 0 0 0.34"/>
          <geom class="visual" type="capsule" size="0.045" fromto="0 0 0 0 0 0.40" rgba="0.7 0.72 0.75 1"/>
          <body name="forearm" pos="0 0 0.40" gravcomp="1">
            <inertial pos="0 0 0.18" mass="2.0" diaginertia="0.025 0.025 0.002"/>
            <joint name="elbow" class="large_joint" axis="0 1 0" range="-2.8 2.8"/>
            <geom name="forearm_collision" class="collision" type="capsule" size="0.04" fromto="0 0 0.06 0 0 0.30"/>
            <geom class="visual" type="capsule" size="0.04" fromto="0 0 0 0 0 0.36" rgba="0.7 0.72 0.75 1"/>
            <body name="wrist_1" pos="0 0 0.36" gravcomp="1">
              <inertial pos="0 0 0.04" mass="0.8" diaginertia="0.001 0.001 0.0006"/>
              <joint name="wrist_pitch" class="small_joint" axis="0 1 0" range="-3.1 3.1"/>
              <geom name="wrist_1_collision" class="collision" type="capsule" size="0.035" fromto="0 0 0.02 0 0 0.06"/>
              <geom class="visual" type="capsule" size="0.035" fromto="0 0 0 0 0 0.08" rgba="0.35 0.35 0.38 1"/>
              <body name="wrist_2" pos="0 0 0.08" gravcomp="1">
                <inertial pos="0 0 0.03" mass="0.6" diaginertia="0.0006 0.0006 0.0004"/>
                <joint name="wrist_yaw" class="small_joint" axis="1 0 0" range="-2.5 2.5"/>
                <geom name="wrist_2_collision" class="collision" type="capsule" size="0.032" fromto="0 0 0.01 0 0 0.05"/>
                <geom class="visual" type="capsule" size="0.032" fromto="0 0 0 0 0 0.06" rgba="0.35 0.35 0.38 1"/>
                <body name="tool" pos="0 0 0.06" gravcomp="1">
                  <inertial pos="0 0 0.04" mass="0.6" diaginertia="0.0008 0.0008 0.0005"/>
                  <joint name="tool_roll" class="small_joint" axis="0 0 1" range="-3.1 3.1"/>
                  <geom name="palm_collision" class="collision" type="box" size="0.035 0.06 0.015" pos="0 0 0.05"/>
                  <geom class="visual" type="box" size="0.035 0.06 0.015" pos="0 0 0.05" rgba="0.2 0.2 0.22 1"/>
                  <geom class="visual" type="cylinder" size="0.03 0.0175" pos="0 0 0.0175" rgba="0.35 0.35 0.38 1"/>
                  <site name="palm_site" pos="0 0 0.065"/>
          <body name="thumb_base" pos="0 0.045 0.065" quat="1 0 0 0" gravcomp="1">
            <inertial pos="0 0 0.006" mass="0.012" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="thumb_abd" class="finger_joint" axis="0 1 0" range="-0.6 0.6"/>
            <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.012" rgba="0.2 0.2 0.22 1"/>
            <body name="thumb_proximal" pos="0 0 0.012" gravcomp="1">
              <inertial pos="0 0 0.025" mass="0.015" diaginertia="3e-6 3e-6 1e-6"/>
              <joint name="thumb_flex1" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
              <geom name="thumb_proximal_collision" class="collision" type="capsule" size="0.011" fromto="0 0 0.008 0 0 0.042"/>
              <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.05" rgba="0.55 0.55 0.6 1"/>
              <body name="thumb_distal" pos="0 0 0.05" gravcomp="1">
                <inertial pos="0 0 0.025" mass="0.025" diaginertia="3e-6 3e-6 1e-6"/>
                <joint name="thumb_flex2" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
                <geom name="thumb_distal_collision" class="collision" type="capsule" size="0.010" fromto="0 0 0.008 0 0 0.024"/>
                <geom class="visual" type="capsule" size="0.010" fromto="0 0 0 0 0 0.03" rgba="0.55 0.55 0.6 1"/>
                <geom name="thumb_tip" class="tip" pos="0 0 0.04"/>
                <site name="thumb_tip_centre" pos="0 0 0.04"/>
                <site name="thumb_tip_reference" pos="0 -0.01 0.04"/>
              </body>
            </body>
          </body>
          <body name="index_base" pos="0.018 -0.045 0.065" quat="0 0 0 1" gravcomp="1">
            <inertial pos="0 0 0.006" mass="0.012" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="index_abd" class="finger_joint" axis="0 1 0" range="-0.6 0.6"/>
            <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.012" rgba="0.2 0.2 0.22 1"/>
            <body name="index_proximal" pos="0 0 0.012" gravcomp="1">
              <inertial pos="0 0 0.025" mass="0.015" diaginertia="3e-6 3e-6 1e-6"/>
              <joint name="index_flex1" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
              <geom name="index_proximal_collision" class="collision" type="capsule" size="0.011" fromto="0 0 0.008 0 0 0.042"/>
              <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.05" rgba="0.55 0.55 0.6 1"/>
              <body name="index_distal" pos="0 0 0.05" gravcomp="1">
                <inertial pos="0 0 0.025" mass="0.025" diaginertia="3e-6 3e-6 1e-6"/>
                <joint name="index_flex2" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
                <geom name="index_distal_collision" class="collision" type="capsule" size="0.010" fromto="0 0 0.008 0 0 0.024"/>
                <geom class="visual" type="capsule" size="0.010" fromto="0 0 0 0 0 0.03" rgba="0.55 0.55 0.6 1"/>
                <geom name="index_tip" class="tip" pos="0 0 0.04"/>
                <site name="index_tip_centre" pos="0 0 0.04"/>
                <site name="index_tip_reference" pos="0 -0.01 0.04"/>
              </body>
            </body>
          </body>
          <body name="middle_base" pos="-0.018 -0.045 0.065" quat="0 0 0 1" gravcomp="1">
            <inertial pos="0 0 0.006" mass="0.012" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="middle_abd" class="finger_joint" axis="0 1 0" range="-0.6 0.6"/>
            <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.012" rgba="0.2 0.2 0.22 1"/>
            <body name="middle_proximal" pos="0 0 0.012" gravcomp="1">
              <inertial pos="0 0 0.025" mass="0.015" diaginertia="3e-6 3e-6 1e-6"/>
              <joint name="middle_flex1" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
              <geom name="middle_proximal_collision" class="collision" type="capsule" size="0.011" fromto="0 0 0.008 0 0 0.042"/>
              <geom class="visual" type="capsule" size="0.011" fromto="0 0 0 0 0 0.05" rgba="0.55 0.55 0.6 1"/>
              <body name="middle_distal" pos="0 0 0.05" gravcomp="1">
                <inertial pos="0 0 0.025" mass="0.025" diaginertia="3e-6 3e-6 1e-6"/>
                <joint name="middle_flex2" class="finger_joint" axis="1 0 0" range="-1.2 1.4"/>
                <geom name="middle_distal_collision" class="collision" type="capsule" size="0.010" fromto="0 0 0.008 0 0 0.024"/>
                <geom class="visual" type="capsule" size="0.010" fromto="0 0 0 0 0 0.03" rgba="0.55 0.55 0.6 1"/>
                <geom name="middle_tip" class="tip" pos="0 0 0.04"/>
                <site name="middle_tip_centre" pos="0 0 0.04"/>
                <site name="middle_tip_reference" pos="0 -0.01 0.04"/>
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
    <position name="servo_shoulder_pan" joint="shoulder_pan" class="large_joint"/>
    <position name="servo_shoulder_lift" joint="shoulder_lift" class="large_joint"/>
    <position name="servo_elbow" joint="elbow" class="large_joint"/>
    <position name="servo_wrist_pitch" joint="wrist_pitch" class="small_joint"/>
    <position name="servo_wrist_yaw" joint="wrist_yaw" class="small_joint"/>
    <position name="servo_tool_roll" joint="tool_roll" class="small_joint"/>
    <position name="servo_thumb_abd" joint="thumb_abd" class="finger_joint"/>
    <position name="servo_thumb_flex1" joint="thumb_flex1" class="finger_joint"/>
    <position name="servo_thumb_flex2" joint="thumb_flex2" class="finger_joint"/>
    <position name="servo_index_abd" joint="index_abd" class="finger_joint"/>
    <position name="servo_index_flex1" joint="index_flex1" class="finger_joint"/>
    <position name="servo_index_flex2" joint="index_flex2" class="finger_joint"/>
    <position name="servo_middle_abd" joint="middle_abd" class="finger_joint"/>
    <position name="servo_middle_flex1" joint="middle_flex1" class="finger_joint"/>
    <position name="servo_middle_flex2" joint="middle_flex2" class="finger_joint"/>
  </actuator>
</mujoco>
