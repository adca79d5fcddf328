<!-- policysearch: object grasping with a 7-DoF arm and a two-finger gripper (the [RS10] §4.1.3 CCRL
     task, rebuilt; see policysearch/tasks/object_grasping.py for the task and its departures).

     Arm: shoulder at (0, 0, 1.05) m above the floor beside a table; at zero angles every link
     points along world +x. Shoulder yaw (z), pitch (y), roll (x); elbow (y); wrist pitch (y),
     yaw (z), roll (x). Links 0.3 / 0.3 / 0.1 m (wrist to palm). Gravity compensation on every arm
     body (an arm controller compensating its own weight), so the position servos settle on their
     targets; servos kp / kv = 10 with force limits, armature 0.05 on every arm joint, implicitfast.

     Gripper (the 8th joint): two parallel pads (0.1 m long, 0.06 m wide) along the hand axis beyond
     the palm, sliding towards each other; the right pad is tied to the left pad's slide joint "grip" by an equality
     constraint, and one position servo drives it (0 open: inner faces 0.05 m from the axis; the
     reflex targets 0.045, 0.025 m past the object's surface, so that the force limit squeezes). Site
     "grasp" is the point between the pads 0.07 m beyond the palm; touch sites cover the pads' inner
     faces (the two hand pressure sensors). Actuator "reflex_latch" only stores the reflex's latch.

     Object: cylinder r 0.03 m, h 0.12 m, 0.2 kg, at the very edge of the table ([RS10]): its side
     flush with the near edge (centre at x = 0.45). Table: box top at z = 0.75, x in [0.42, 1.02].

     Collisions: the arm's geoms (not the upper arm's) touch the table and the object, not each
     other; the object touches the table and the floor. Sensor "table_contacts" counts arm-table
     contacts (the table penalty). -->
<mujoco model="object_grasping">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" integrator="implicitfast" gravity="0 0 -9.81" cone="elliptic">
    <flag autoreset="disable"/>
  </option>
  <default>
    <geom contype="2" conaffinity="1" rgba="0.55 0.58 0.62 1" friction="1 0.005 0.0001"/>
    <joint armature="0.05" damping="0.5"/>
    <position ctrllimited="true"/>
    <default class="pad">
      <geom type="box" size="0.05 0.005 0.03" mass="0.05" rgba="0.85 0.75 0.65 1" friction="1.5 0.005 0.0001"
            condim="4"/>
    </default>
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
    <light name="top" pos="0.4 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="1" conaffinity="1"/>
    <camera name="side" pos="0.5 -1.4 1.25" xyaxes="1 0 0 0 0.25 1" fovy="45"/>
    <geom name="table" type="box" pos="0.72 0 0.375" size="0.3 0.4 0.375" rgba="0.6 0.45 0.3 1" contype="1" conaffinity="3"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.5" size="0.06 0.5" rgba="0.3 0.3 0.33 1" contype="0" conaffinity="0"/>
    <body name="upper_arm" pos="0 0 1.05" gravcomp="1">
      <joint name="shoulder_yaw" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
      <joint name="shoulder_pitch" type="hinge" axis="0 -1 0" range="-2 2"/>
      <joint name="shoulder_roll" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.035" mass="1.5" contype="0" conaffinity="0"/>
      <body name="forearm" pos="0.3 0 0" gravcomp="1">
        <joint name="elbow" type="hinge" axis="0 -1 0" range="-2.5 2.5"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0"/>
        <body name="hand" pos="0.3 0 0" gravcomp="1">
          <joint name="wrist_pitch" type="hinge" axis="0 -1 0" range="-2 2"/>
          <joint name="wrist_yaw" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
          <joint name="wrist_roll" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
          <geom type="capsule" fromto="0 0 0 0.08 0 0" size="0.025" mass="0.3"/>
          <geom name="palm" type="box" pos="0.095 0 0" size="0.005 0.06 0.025" mass="0.1" rgba="0.8 0.7 0.6 1"/>
          <site name="grasp" pos="0.17 0 0" size="0.008" rgba="1 0 0 1"/>
          <body name="pad_left" pos="0.15 0.055 0" gravcomp="1">
            <joint name="grip" type="slide" axis="0 -1 0" range="0 0.045" armature="0.01" damping="2"/>
            <geom name="pad_left" class="pad"/>
            <site name="touch_left" type="box" pos="0 -0.004 0" size="0.051 0.003 0.031" rgba="0 0 0 0"/>
          </body>
          <body name="pad_right" pos="0.15 -0.055 0" gravcomp="1">
            <joint name="grip_right" type="slide" axis="0 1 0" range="0 0.045" armature="0.01" damping="2"/>
            <geom name="pad_right" class="pad"/>
            <site name="touch_right" type="box" pos="0 0.004 0" size="0.051 0.003 0.031" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
    </body>
    <body name="object" pos="0.45 0 0.81">
      <freejoint name="object"/>
      <geom name="object" type="cylinder" size="0.03 0.06" mass="0.2" condim="4" friction="1 0.005 0.0001"
            rgba="0.2 0.5 0.9 1" contype="1" conaffinity="3"/>
    </body>
  </worldbody>
  <equality>
    <joint joint1="grip_right" joint2="grip" polycoef="0 1 0 0 0" solref="0.01 1"/>
  </equality>
  <actuator>
    <position name="shoulder_yaw" joint="shoulder_yaw" kp="400" kv="40" ctrlrange="-1.5 1.5" forcerange="-80 80"/>
    <position name="shoulder_pitch" joint="shoulder_pitch" kp="400" kv="40" ctrlrange="-2 2" forcerange="-80 80"/>
    <position name="shoulder_roll" joint="shoulder_roll" kp="400" kv="40" ctrlrange="-1.5 1.5" forcerange="-80 80"/>
    <position name="elbow" joint="elbow" kp="300" kv="30" ctrlrange="-2.5 2.5" forcerange="-60 60"/>
    <position name="wrist_pitch" joint="wrist_pitch" kp="100" kv="10" ctrlrange="-2 2" forcerange="-20 20"/>
    <position name="wrist_yaw" joint="wrist_yaw" kp="100" kv="10" ctrlrange="-1.5 1.5" forcerange="-20 20"/>
    <position name="wrist_roll" joint="wrist_roll" kp="100" kv="10" ctrlrange="-1.5 1.5" forcerange="-20 20"/>
    <position name="grip" joint="grip" kp="600" kv="10" ctrlrange="0 0.045" forcerange="-12 12"/>
    <!-- the reflex's latch: no force (zero gain), integrator dynamics at zero control, so its
         activation, part of the full-physics state, keeps what the task sets (1: closed for good) -->
    <general name="reflex_latch" joint="grip" dyntype="integrator" gainprm="0" biasprm="0 0 0" ctrllimited="false"
             actlimited="true" actrange="0 1"/>
  </actuator>
  <sensor>
    <jointpos joint="shoulder_yaw"/><jointpos joint="shoulder_pitch"/><jointpos joint="shoulder_roll"/>
    <jointpos joint="elbow"/><jointpos joint="wrist_pitch"/><jointpos joint="wrist_yaw"/>
    <jointpos joint="wrist_roll"/><jointpos joint="grip"/>
    <jointvel joint="shoulder_yaw"/><jointvel joint="shoulder_pitch"/><jointvel joint="shoulder_roll"/>
    <jointvel joint="elbow"/><jointvel joint="wrist_pitch"/><jointvel joint="wrist_yaw"/>
    <jointvel joint="wrist_roll"/><jointvel joint="grip"/>
    <actuatorfrc actuator="shoulder_yaw"/><actuatorfrc actuator="shoulder_pitch"/><actuatorfrc actuator="shoulder_roll"/>
    <actuatorfrc actuator="elbow"/><actuatorfrc actuator="wrist_pitch"/><actuatorfrc actuator="wrist_yaw"/>
    <actuatorfrc actuator="wrist_roll"/><actuatorfrc actuator="grip"/>
    <touch name="touch_left" site="touch_left"/>
    <touch name="touch_right" site="touch_right"/>
    <framequat name="hand_quat" objtype="site" objname="grasp"/>
    <framepos name="hand_pos" objtype="site" objname="grasp"/>
    <framepos name="object_pos" objtype="body" objname="object"/>
    <contact name="table_contacts" subtree1="upper_arm" geom2="table" data="found" reduce="none"/>
  </sensor>
</mujoco>
