<!--
  ISAC right arm, simulated (MuJoCo MJCF; Pinocchio reads the same file).

  World frame: z up; the robot sits at the origin facing +y, so its right is +x.
  The page frame is aligned with the world: x to the writer's right, y away from
  the body ("up" on the page), z out of the paper; its origin is the paper's
  near-left corner on the top surface (site "paper").

  Six revolute joints, human-like lengths and limits:
    shoulder: sh_flex (about +x), sh_abd (about -y: positive lifts the right arm
    sideways), sh_rot (about the upper arm's long axis); elbow (about +x);
    wrist: wr_flex (about +x), wr_dev (about +y).
  Upper arm 0.30 m, forearm 0.27 m, hand 0.08 m; the pen is rigidly part of the hand.
  Only the pen-tip sphere collides, and only with the paper and the table.
-->
<mujoco model="isac_right_arm">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <!-- elliptic friction cones, not MuJoCo's default pyramidal ones: with pyramids a pen sliding at
       200-800 mm/s hopped off the paper (8 extra strokes of ink in 40 rehearsed digits; 2 with ellipses).
       A 1 ms step (two per 500 Hz control step; 10 us each): at 2 ms the stiff pen-paper contact still let
       the fastest strokes hop (4 extra strokes in the 9 hardest of 100 digits; 1 at 1 ms) -->
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81" cone="elliptic"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <joint type="hinge" damping="0.5" armature="0.01" limited="true"/>
    <geom contype="0" conaffinity="0"/>
    <site rgba="1 0 0 0.5"/>
    <general gaintype="fixed" biastype="affine" gainprm="0" biasprm="0 0 0"/>
  </default>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.55 0.57 0.6" rgb2="0.5 0.52 0.55" width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="6 6"/>
    <material name="wood" rgba="0.62 0.47 0.32 1"/>
    <material name="paper" rgba="0.98 0.98 0.96 1"/>
    <material name="limb" rgba="0.55 0.62 0.72 1"/>
    <material name="joint" rgba="0.3 0.33 0.38 1"/>
    <material name="pen" rgba="0.1 0.2 0.6 1"/>
  </asset>

  <worldbody>
    <light pos="0.3 0.2 2.5" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor_mat"/>

    <!-- table: top surface at z = 0.72 -->
    <geom name="table" type="box" pos="0.15 0.40 0.70" size="0.45 0.28 0.02" material="wood"
          contype="2" conaffinity="2"/>

    <!-- torso (static, visual only) -->
    <geom name="torso" type="box" pos="0 -0.05 1.0" size="0.16 0.09 0.25" material="joint"/>
    <geom name="head" type="sphere" pos="0 -0.05 1.38" size="0.1" material="limb"/>

    <camera name="scene" pos="0.80 0.95 1.40" mode="targetbody" target="paper_body" fovy="50"/>
    <camera name="page" pos="0.22 0.4185 1.20" xyaxes="1 0 0 0 1 0" fovy="35"/>

    <!-- right arm -->
    <body name="upper_arm" pos="0.20 0 1.10" gravcomp="1">
      <joint name="sh_flex" axis="1 0 0" range="-0.8 2.8"/>
      <joint name="sh_abd" axis="0 -1 0" range="-0.4 2.6"/>
      <joint name="sh_rot" axis="0 0 -1" range="-1.4 1.4"/>
      <geom name="shoulder" type="sphere" size="0.05" material="joint" mass="0.3"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.27" size="0.04" material="limb" mass="2.0"/>
      <body name="forearm" pos="0 0 -0.30" gravcomp="1">
        <joint name="elbow" axis="1 0 0" range="0.0 2.5" damping="0.3"/>
        <geom name="elbow" type="sphere" size="0.04" material="joint" mass="0.2"/>
        <geom name="forearm" type="capsule" fromto="0 0 -0.03 0 0 -0.245" size="0.033" material="limb" mass="1.2"/>
        <body name="hand" pos="0 0 -0.27" gravcomp="1">
          <joint name="wr_flex" axis="1 0 0" range="-1.2 1.2" damping="0.1"/>
          <joint name="wr_dev" axis="0 1 0" range="-0.5 0.35" damping="0.1"/>
          <!-- wrist force-torque sensor site, at the wrist joint centre -->
          <site name="wrist_ft" pos="0 0 0" size="0.012" rgba="0.9 0.6 0 1"/>
          <geom name="wrist" type="sphere" size="0.028" material="joint" mass="0.05"/>
          <geom name="palm" type="box" pos="0 -0.005 -0.045" size="0.04 0.015 0.04" material="limb" mass="0.4"/>
          <!-- pen: held at the palm, pointing forward-down when the forearm is horizontal;
               axis d = (0, -cos 35deg, -sin 35deg) in the hand frame, tip 0.10 m from the grip -->
          <geom name="pen" type="capsule" fromto="0 0.00577 -0.04765 0 -0.10192 -0.13236" size="0.004" material="pen" mass="0.015"/>
          <!-- tip sphere centred 0.5 mm behind the tip along the pen axis, so the site "pen_tip"
               lies on its surface: touching the paper leaves the site ~0.07 mm above it -->
          <geom name="pen_tip_geom" type="sphere" pos="0 -0.10151 -0.13207" size="0.0005" rgba="0 0 0 1"
                contype="2" conaffinity="2" condim="3" friction="0.2 0.005 0.0001" solref="0.004 1" solimp="0 0.95 0.0005 0.5 2" mass="0.001"/>
          <site name="pen_tip" pos="0 -0.10192 -0.13236" size="0.0015" rgba="1 0 0 0.3"/>
        </body>
      </body>
    </body>
    <!-- pen/paper contact: solimp dmin = 0 makes the contact force grow smoothly from zero with
         penetration (~25 um at 1.2 N) instead of a hard impact at the boundary, so the sliding,
         pressed pen stays in contact; with the default impedance it chatters (no force on up
         to 80 % of the pen-down steps, measured). solref's time constant 4 ms (at least twice the step, the
         least MuJoCo keeps stable), not 10 ms: the softer contact let a pen sliding at 200-500 mm/s
         hop 0.05-0.09 mm off the paper for 2-6 ms, a visible gap in the ink (8 in 20 digits; 1 at 4 ms). -->
    <!-- paper (after the arm: Pinocchio's MJCF parser reads only the first body tree): A4 (210 x 297 mm), 0.2 mm thick, lying on the table -->
    <body name="paper_body" pos="0.22 0.4185 0.7201">
      <geom name="paper" type="box" size="0.105 0.1485 0.0001" material="paper"
            contype="2" conaffinity="2" friction="0.2 0.005 0.0001" solref="0.004 1" solimp="0 0.95 0.0005 0.5 2"/>
      <!-- page frame: near-left corner, on the top surface -->
      <site name="paper" pos="-0.105 -0.1485 0.0001" size="0.003" rgba="0 0.6 0 1"/>
    </body>

  </worldbody>

  <actuator>
    <!-- joint servos: position PD written as affine general actuators; ArmPhysics sets
         gains at run time (zero in teach mode). Gravity is cancelled by gravcomp. -->
    <general name="sh_flex" joint="sh_flex"/>
    <general name="sh_abd" joint="sh_abd"/>
    <general name="sh_rot" joint="sh_rot"/>
    <general name="elbow" joint="elbow"/>
    <general name="wr_flex" joint="wr_flex"/>
    <general name="wr_dev" joint="wr_dev"/>
  </actuator>

  <sensor>
    <force name="wrist_force" site="wrist_ft"/>
    <torque name="wrist_torque" site="wrist_ft"/>
    <touch name="pen_touch" site="pen_tip"/>
  </sensor>
</mujoco>
