<!--
  arm7: a seven-joint arm on the table, holding a pen (MuJoCo MJCF; Pinocchio reads the same file).

  World frame: z up, as in the ISAC arm's arm.xml, and the same table and A4 sheet at the same place: the page
  frame (site "paper") is the paper's near-left corner on its top surface, x to the writer's right, y away from
  the writer, z out of the paper.

  A KUKA-LBR-like chain (shoulder 3, elbow 1, wrist 3: every other axis along the link, the others across it),
  on a column standing on the table at the page's left (base at x = -0.25 m, y = 0.40 m; shoulder centre
  0.36 m above the table top). At q = 0 the arm points straight up.
    shoulder: base_yaw (about z, the column), sh_pitch (about y), upper_roll (about the upper arm);
    elbow (about y);
    wrist: fore_roll (about the forearm), wr_pitch (about y), wr_roll (about the hand's axis).
  Upper arm 0.34 m, forearm 0.29 m, hand 0.07 m (wrist centre to the pen's grip); the pen, 0.10 m from grip to
  tip, is rigidly part of the hand, tilted 30 deg off the hand's axis (so wr_roll swings it).
  Seven joints for a three- or six-dimensional task: the arm is redundant, its elbow free to swivel about the
  shoulder-wrist line (the tracker keeps it at the plan's reference, in the task's null space).
  Only the pen-tip sphere collides, and only with the paper and the table.
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <!-- the same options as arm.xml, which the ink depends on: elliptic friction cones (with pyramids a sliding
       pen hops off the paper), a 1 ms step, implicitfast (the servos' damping integrated implicitly) -->
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81" cone="elliptic"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <!-- passive damping, N m s/rad: it damps the elbow's free swivel while the teacher drags the compliant arm -->
    <joint type="hinge" damping="0.8" armature="0.01" limited="true"/>
    <geom contype="0" conaffinity="0"/>
    <site rgba="1 0 0 0.5"/>
    <general gaintype="fixed" biastype="affine" gainprm="0" biasprm="0 0 0"/>
  </default>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.55 0.57 0.6" rgb2="0.5 0.52 0.55" width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="6 6"/>
    <material name="wood" rgba="0.62 0.47 0.32 1"/>
    <material name="paper" rgba="0.98 0.98 0.96 1"/>
    <material name="link" rgba="0.85 0.52 0.18 1"/>
    <material name="joint" rgba="0.3 0.33 0.38 1"/>
    <material name="pen" rgba="0.1 0.2 0.6 1"/>
  </asset>

  <worldbody>
    <light pos="0.3 0.2 2.5" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor_mat"/>

    <!-- table: top surface at z = 0.72 (as in arm.xml) -->
    <geom name="table" type="box" pos="0.15 0.40 0.70" size="0.45 0.28 0.02" material="wood"
          contype="2" conaffinity="2"/>

    <!-- the column on the table (static, visual only; it stops short of the shoulder) -->
    <geom name="base" type="cylinder" pos="-0.25 0.40 0.725" size="0.08 0.005" material="joint"/>
    <geom name="column" type="cylinder" pos="-0.25 0.40 0.86" size="0.05 0.14" material="joint"/>

    <camera name="scene" pos="0.80 0.95 1.40" mode="targetbody" target="paper_body" fovy="50"/>
    <camera name="page" pos="0.22 0.4185 1.20" xyaxes="1 0 0 0 1 0" fovy="35"/>

    <!-- the arm: the first body tree of <worldbody> (Pinocchio's MJCF parser reads only that) -->
    <body name="upper_arm" pos="-0.25 0.40 1.08" gravcomp="1">
      <joint name="base_yaw" axis="0 0 1" range="-2.9 2.9"/>
      <joint name="sh_pitch" axis="0 1 0" range="-2.0 2.0"/>
      <joint name="upper_roll" axis="0 0 1" range="-2.9 2.9"/>
      <geom name="shoulder" type="sphere" size="0.055" material="joint" mass="0.4"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0.035 0 0 0.305" size="0.045" material="link" mass="2.4"/>
      <body name="forearm" pos="0 0 0.34" gravcomp="1">
        <joint name="elbow" axis="0 1 0" range="-2.4 2.4" damping="0.5"/>
        <geom name="elbow" type="sphere" size="0.045" material="joint" mass="0.3"/>
        <geom name="forearm" type="capsule" fromto="0 0 0.035 0 0 0.26" size="0.036" material="link" mass="1.3"/>
        <body name="hand" pos="0 0 0.29" gravcomp="1">
          <joint name="fore_roll" axis="0 0 1" range="-2.9 2.9" damping="0.2"/>
          <joint name="wr_pitch" axis="0 1 0" range="-2.0 2.0" damping="0.2"/>
          <joint name="wr_roll" axis="0 0 1" range="-3.0 3.0" damping="0.1"/>
          <!-- wrist force-torque sensor site, at the wrist's centre (where its three axes meet) -->
          <site name="wrist_ft" pos="0 0 0" size="0.012" rgba="0.9 0.6 0 1"/>
          <geom name="wrist" type="sphere" size="0.03" material="joint" mass="0.1"/>
          <geom name="flange" type="cylinder" pos="0 0 0.045" size="0.032 0.02" material="link" mass="0.35"/>
          <!-- pen: gripped 0.07 m from the wrist's centre on the hand's axis, tilted 30 deg towards the hand's
               -x: axis d = (-sin 30deg, 0, cos 30deg) in the hand frame, tip 0.10 m from the grip -->
          <geom name="pen" type="capsule" fromto="0.006 0 0.059608 -0.048 0 0.153138" size="0.004" material="pen" mass="0.015"/>
          <!-- tip sphere centred 0.5 mm behind the tip along the pen axis, so the site "pen_tip" lies on its
               surface; its contact parameters are arm.xml's, which the ink depends on -->
          <geom name="pen_tip_geom" type="sphere" pos="-0.04975 0 0.15617" size="0.0005" rgba="0 0 0 1"
                contype="2" conaffinity="2" condim="3" friction="0.2 0.005 0.0001" solref="0.004 1" solimp="0 0.95 0.0005 0.5 2" mass="0.001"/>
          <site name="pen_tip" pos="-0.05 0 0.156603" size="0.0015" rgba="1 0 0 0.3"/>
        </body>
      </body>
    </body>

    <!-- paper (after the arm): A4 (210 x 297 mm), 0.2 mm thick, lying on the table, the same sheet at the same
         place as in arm.xml with the same contact (solimp dmin = 0: the force grows smoothly from zero with
         penetration; solref 4 ms: the softer 10 ms contact let a fast pen hop off the paper) -->
    <body name="paper_body" pos="0.22 0.4185 0.7201">
      <geom name="paper" type="box" size="0.105 0.1485 0.0001" material="paper"
            contype="2" conaffinity="2" friction="0.2 0.005 0.0001" solref="0.004 1" solimp="0 0.95 0.0005 0.5 2"/>
      <!-- page frame: near-left corner, on the top surface -->
      <site name="paper" pos="-0.105 -0.1485 0.0001" size="0.003" rgba="0 0.6 0 1"/>
    </body>

  </worldbody>

  <actuator>
    <!-- joint servos: position PD written as affine general actuators; BodyPhysics sets the gains at run time
         (zero in teach mode). Gravity is cancelled by gravcomp. -->
    <general name="base_yaw" joint="base_yaw"/>
    <general name="sh_pitch" joint="sh_pitch"/>
    <general name="upper_roll" joint="upper_roll"/>
    <general name="elbow" joint="elbow"/>
    <general name="fore_roll" joint="fore_roll"/>
    <general name="wr_pitch" joint="wr_pitch"/>
    <general name="wr_roll" joint="wr_roll"/>
  </actuator>

  <sensor>
    <force name="wrist_force" site="wrist_ft"/>
    <torque name="wrist_torque" site="wrist_ft"/>
    <touch name="pen_touch" site="pen_tip"/>
  </sensor>
</mujoco>
