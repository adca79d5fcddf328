<!-- policysearch: ball catching with a 3-DoF arm and a four-finger hand (the [RS10] §4.1.4 task, rebuilt).

     The arm moves in the vertical x-z plane: shoulder, elbow and wrist hinges about -y (positive
     angles lift a link), links along their local +x. At the catch posture q0 = (0.785, -1.571, 0.785)
     the upper arm points 45 deg up, the forearm 45 deg down and the hand level, palm up; the palm
     centre (site "palm") is then at (0.524, 0, 1.0). Gravity compensation and passive joint springs
     about q0 (an impedance-controlled arm; the policy's torques add to them) hold that posture at
     zero torque, so an untrained policy lets the ball drop onto an open, level palm.

     Hand: a palm box with one finger at each corner (fingers at edge centres let balls near a corner
     escape); each finger has two hinges about the axis tangential to the palm, and all eight are
     tied to finger 1's first joint by equality constraints (polycoef 0 1 0 0 0), which one position
     servo drives: open (0) ... closed. Stiff equality solref keeps the coupled joints within a few
     mrad of the driver while gripping; armature keeps the light finger servo stable at 2 ms.
     Fingers of two 0.06 m links closed to 1.5 rad make a fist that a ball cannot enter: closing
     too early fails as surely as closing too late.

     Ball: r = 0.05 m, 0.1 kg; its contacts are strongly damped (solref 0.01 5: it lands on the
     palm without bouncing out), which widens the window of closing times that catch to about
     0.1 s (control steps 10-14 of a 0.4 m drop, measured when the model was built).

     Collisions: the ball touches the robot and the floor; the robot touches nothing else. -->
<mujoco model="ball_catching">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81">
    <flag autoreset="disable"/>
  </option>
  <default>
    <geom contype="2" conaffinity="0" rgba="0.55 0.58 0.62 1" friction="1 0.005 0.0001"/>
    <default class="finger">
      <joint type="hinge" range="-0.1 1.6" armature="0.001" damping="0.002"/>
      <geom type="capsule" size="0.008" rgba="0.85 0.75 0.65 1" mass="0.01"/>
    </default>
    <equality solref="0.004 1"/>
  </default>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.15 0.2 0.3" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1=".85 .87 .9" rgb2=".75 .78 .82"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light name="top" pos="0.3 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="1" conaffinity="1"/>
    <camera name="side" pos="0.4 -1.3 1.2" xyaxes="1 0 0 0 0.12 1" fovy="45"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.48" size="0.05 0.48" rgba="0.3 0.3 0.33 1"/>
    <geom name="shoulder_housing" type="sphere" pos="0 0 1.0" size="0.05" rgba="0.3 0.3 0.33 1"/>
    <body name="upper_arm" pos="0 0 1.0" gravcomp="1">
      <joint name="shoulder" type="hinge" axis="0 -1 0" range="-2.618 2.618" stiffness="60" springref="0.785"
             damping="6" armature="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.035" mass="1.5"/>
      <body name="forearm" pos="0.3 0 0" gravcomp="1">
        <joint name="elbow" type="hinge" axis="0 -1 0" range="-2.618 2.618" stiffness="30" springref="-1.571"
               damping="3" armature="0.02"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0"/>
        <body name="hand" pos="0.3 0 0" gravcomp="1">
          <joint name="wrist" type="hinge" axis="0 -1 0" range="-2.618 2.618" stiffness="5" springref="0.785"
                 damping="0.3" armature="0.005"/>
          <geom type="capsule" fromto="0 0 0 0.055 0 0" size="0.02" mass="0.2"/>
          <!-- palm 0.09 x 0.09 x 0.02 m, centred 0.1 m along the hand link -->
          <geom name="palm" type="box" pos="0.1 0 0" size="0.045 0.045 0.01" mass="0.1" rgba="0.8 0.7 0.6 1"/>
          <site name="palm" pos="0.1 0 0" size="0.01" rgba="1 0 0 1"/>
          <!-- fingers at the corners (+-0.045, +-0.045) of the palm's top face, pointing outwards
               along the diagonal; each one's hinge axis is tangential, so positive angles curl it
               up and over the palm (range -0.1 ... 1.6 rad) -->
          <body name="finger1" pos="0.145 0.045 0.01" euler="0 0 0.785" gravcomp="1">
            <joint name="finger1_base" class="finger" axis="0 -1 0"/>
            <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            <body pos="0.06 0 0" gravcomp="1">
              <joint name="finger1_tip" class="finger" axis="0 -1 0"/>
              <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            </body>
          </body>
          <body name="finger2" pos="0.055 0.045 0.01" euler="0 0 2.356" gravcomp="1">
            <joint name="finger2_base" class="finger" axis="0 -1 0"/>
            <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            <body pos="0.06 0 0" gravcomp="1">
              <joint name="finger2_tip" class="finger" axis="0 -1 0"/>
              <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            </body>
          </body>
          <body name="finger3" pos="0.055 -0.045 0.01" euler="0 0 -2.356" gravcomp="1">
            <joint name="finger3_base" class="finger" axis="0 -1 0"/>
            <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            <body pos="0.06 0 0" gravcomp="1">
              <joint name="finger3_tip" class="finger" axis="0 -1 0"/>
              <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            </body>
          </body>
          <body name="finger4" pos="0.145 -0.045 0.01" euler="0 0 -0.785" gravcomp="1">
            <joint name="finger4_base" class="finger" axis="0 -1 0"/>
            <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            <body pos="0.06 0 0" gravcomp="1">
              <joint name="finger4_tip" class="finger" axis="0 -1 0"/>
              <geom class="finger" fromto="0 0 0 0.06 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="ball" pos="0.524 0 1.46">
      <freejoint name="ball"/>
      <geom name="ball" type="sphere" size="0.05" mass="0.1" condim="4" friction="1 0.005 0.0001" solref="0.01 5"
            contype="1" conaffinity="2" rgba="1 0.55 0.1 1"/>
    </body>
  </worldbody>
  <equality>
    <joint joint1="finger1_tip" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger2_base" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger2_tip" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger3_base" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger3_tip" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger4_base" joint2="finger1_base" polycoef="0 1 0 0 0"/>
    <joint joint1="finger4_tip" joint2="finger1_base" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="20" ctrlrange="-1 1"/>
    <motor name="elbow" joint="elbow" gear="10" ctrlrange="-1 1"/>
    <motor name="wrist" joint="wrist" gear="5" ctrlrange="-1 1"/>
    <!-- target angle of every finger joint, rad -->
    <position name="grip" joint="finger1_base" kp="5" ctrlrange="0 1.5"/>
  </actuator>
</mujoco>
