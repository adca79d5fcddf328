<!-- policysearch: an 11-DoF biped for robust standing (the [RS10] §4.1.2 task, rebuilt).

     1.8 m tall (head centre 1.68 m at the standing pose), 39 kg: pelvis 6 kg (free body, the
     root), torso 14 kg and head 4 kg above one waist pitch hinge, per leg thigh 4 kg, shin 2.5 kg,
     foot 1 kg; hips 0.2 m apart. Per leg: hip yaw (z), hip roll (x), hip pitch (y), knee (y),
     ankle pitch (y) - 10 joints - plus the waist: 11 actuated hinges. Every joint angle is 0 at
     the standing pose (legs straight, torso upright) and its range is symmetric about it, so the
     action a = 0 (mid-range target) stands upright.

     Feet: boxes 0.26 x 0.12 m whose ankle sits 0.07 m in front of the heel (a short heel, a
     long toe); only the four corner spheres of each sole touch the floor (condim 3, Coulomb
     friction 1.0); the rest of the robot collides with nothing, the task ends an episode once
     the head is low (fallen). A touch site per sole sums its normal contact forces.

     Actuators (the [RS10]/PyBrain joint scales s = 0.2 waist and hip yaw, 0.5 hip roll and ankle,
     2.0 hip pitch and knee, times maxPower 100 N m): position servos kp = 1600 s N m/rad,
     kv = 160 s N m s/rad, force clipped to +-100 s N m - PyBrain's saturated PD
     tanh(16 (q* - q - qdot)) 100 s as a clipped ramp of the same slope and maximum torque, the
     velocity gain cut to a tenth (PyBrain's kv = kp rocks in a numerical limit cycle at the
     5 ms step; the task module says more).
     implicitfast integrates the velocity gain and the joint damping implicitly; armature 0.1
     keeps the stiff servos stable at the 5 ms step (2 ms gave the same push outcomes at 2.5
     times the cost). Two more actuators push the torso: horizontal forces (N, world x and y) at
     the site "push", the torso's centre, through a site transmission referred to the
     world-fixed site "world". -->
<mujoco model="biped_standing">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag autoreset="disable"/>
  </option>
  <default>
    <joint type="hinge" armature="0.1" damping="2.0"/>
    <geom contype="0" conaffinity="0" rgba="0.55 0.58 0.62 1"/>
    <default class="sole">
      <geom type="sphere" size="0.02" contype="1" conaffinity="0" condim="3" friction="1 0.005 0.0001"
            rgba="0.3 0.3 0.33 1" mass="0"/>
    </default>
    <!-- s = 0.2, 0.5, 2.0: kp = 1600 s, kv = 160 s, forcerange +-100 s -->
    <default class="s02">
      <position kp="320" kv="32" forcerange="-20 20"/>
    </default>
    <default class="s05">
      <position kp="800" kv="80" forcerange="-50 50"/>
    </default>
    <default class="s20">
      <position kp="3200" kv="320" forcerange="-200 200"/>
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
    <light name="top" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="5 5 0.1" material="floor" contype="1" conaffinity="1"/>
    <site name="world" pos="0 0 0" size="0.01" rgba="0 0 0 0"/>
    <camera name="side" pos="0.3 -3.6 1.1" xyaxes="1 0 0 0 0.05 1" fovy="45"/>
    <body name="pelvis" pos="0 0 0.92">
      <freejoint name="root"/>
      <geom name="pelvis" type="box" size="0.08 0.14 0.07" pos="0 0 0.06" mass="6"/>
      <body name="torso" pos="0 0 0.13">
        <joint name="waist" axis="0 1 0" range="-0.5 0.5"/>
        <geom name="torso" type="capsule" fromto="0 0 0.08 0 0 0.36" size="0.12" mass="14"/>
        <site name="push" pos="0 0 0.22" size="0.02" rgba="1 0 0 1"/>
        <body name="head" pos="0 0 0.63">
          <geom name="neck" type="capsule" fromto="0 0 -0.15 0 0 -0.08" size="0.04" mass="0.1"/>
          <geom name="head" type="sphere" size="0.11" mass="3.9" rgba="0.85 0.75 0.65 1"/>
          <site name="head" pos="0 0 0" size="0.01"/>
        </body>
      </body>
      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_yaw_l" axis="0 0 1" range="-0.5 0.5"/>
        <joint name="hip_roll_l" axis="1 0 0" range="-0.5 0.5"/>
        <joint name="hip_pitch_l" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.06" mass="4"/>
        <body name="shin_l" pos="0 0 -0.42">
          <joint name="knee_l" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.045" mass="2.5"/>
          <body name="foot_l" pos="0 0 -0.42">
            <joint name="ankle_l" axis="0 1 0" range="-0.5 0.5"/>
            <geom type="box" pos="0.06 0 -0.045" size="0.13 0.06 0.025" mass="1"/>
            <geom class="sole" pos="-0.05 0.04 -0.06"/>
            <geom class="sole" pos="-0.05 -0.04 -0.06"/>
            <geom class="sole" pos="0.17 0.04 -0.06"/>
            <geom class="sole" pos="0.17 -0.04 -0.06"/>
            <site name="sole_l" type="box" pos="0.06 0 -0.08" size="0.14 0.06 0.03" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_yaw_r" axis="0 0 1" range="-0.5 0.5"/>
        <joint name="hip_roll_r" axis="1 0 0" range="-0.5 0.5"/>
        <joint name="hip_pitch_r" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.06" mass="4"/>
        <body name="shin_r" pos="0 0 -0.42">
          <joint name="knee_r" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.045" mass="2.5"/>
          <body name="foot_r" pos="0 0 -0.42">
            <joint name="ankle_r" axis="0 1 0" range="-0.5 0.5"/>
            <geom type="box" pos="0.06 0 -0.045" size="0.13 0.06 0.025" mass="1"/>
            <geom class="sole" pos="-0.05 0.04 -0.06"/>
            <geom class="sole" pos="-0.05 -0.04 -0.06"/>
            <geom class="sole" pos="0.17 0.04 -0.06"/>
            <geom class="sole" pos="0.17 -0.04 -0.06"/>
            <site name="sole_r" type="box" pos="0.06 0 -0.08" size="0.14 0.06 0.03" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- the [RS10]/PyBrain order and scales: waist, hip yaw, hip roll, hip pitch, knee, ankle -->
    <position name="waist" class="s02" joint="waist" ctrlrange="-0.5 0.5"/>
    <position name="hip_yaw_l" class="s02" joint="hip_yaw_l" ctrlrange="-0.5 0.5"/>
    <position name="hip_yaw_r" class="s02" joint="hip_yaw_r" ctrlrange="-0.5 0.5"/>
    <position name="hip_roll_l" class="s05" joint="hip_roll_l" ctrlrange="-0.5 0.5"/>
    <position name="hip_roll_r" class="s05" joint="hip_roll_r" ctrlrange="-0.5 0.5"/>
    <position name="hip_pitch_l" class="s20" joint="hip_pitch_l" ctrlrange="-1 1"/>
    <position name="hip_pitch_r" class="s20" joint="hip_pitch_r" ctrlrange="-1 1"/>
    <position name="knee_l" class="s20" joint="knee_l" ctrlrange="-1 1"/>
    <position name="knee_r" class="s20" joint="knee_r" ctrlrange="-1 1"/>
    <position name="ankle_l" class="s05" joint="ankle_l" ctrlrange="-0.5 0.5"/>
    <position name="ankle_r" class="s05" joint="ankle_r" ctrlrange="-0.5 0.5"/>
    <!-- the push: horizontal force in N on the torso, world x and y -->
    <general name="push_x" site="push" refsite="world" gear="1 0 0 0 0 0"/>
    <general name="push_y" site="push" refsite="world" gear="0 1 0 0 0 0"/>
  </actuator>
  <sensor>
    <jointpos joint="waist"/> <jointpos joint="hip_yaw_l"/> <jointpos joint="hip_yaw_r"/>
    <jointpos joint="hip_roll_l"/> <jointpos joint="hip_roll_r"/> <jointpos joint="hip_pitch_l"/>
    <jointpos joint="hip_pitch_r"/> <jointpos joint="knee_l"/> <jointpos joint="knee_r"/>
    <jointpos joint="ankle_l"/> <jointpos joint="ankle_r"/>
    <jointvel joint="waist"/> <jointvel joint="hip_yaw_l"/> <jointvel joint="hip_yaw_r"/>
    <jointvel joint="hip_roll_l"/> <jointvel joint="hip_roll_r"/> <jointvel joint="hip_pitch_l"/>
    <jointvel joint="hip_pitch_r"/> <jointvel joint="knee_l"/> <jointvel joint="knee_r"/>
    <jointvel joint="ankle_l"/> <jointvel joint="ankle_r"/>
    <actuatorfrc actuator="waist"/> <actuatorfrc actuator="hip_yaw_l"/> <actuatorfrc actuator="hip_yaw_r"/>
    <actuatorfrc actuator="hip_roll_l"/> <actuatorfrc actuator="hip_roll_r"/> <actuatorfrc actuator="hip_pitch_l"/>
    <actuatorfrc actuator="hip_pitch_r"/> <actuatorfrc actuator="knee_l"/> <actuatorfrc actuator="knee_r"/>
    <actuatorfrc actuator="ankle_l"/> <actuatorfrc actuator="ankle_r"/>
    <touch name="touch_l" site="sole_l"/> <touch name="touch_r" site="sole_r"/>
    <framequat name="head_quat" objtype="site" objname="head"/>
    <accelerometer name="head_acc" site="head"/>
  </sensor>
</mujoco>
