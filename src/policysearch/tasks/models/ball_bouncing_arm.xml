<!-- policysearch: a 7-DoF arm holding a racket (the [TH] ch. 4 ball-bouncing setup, rebuilt).
     Included by ball_bouncing.xml (free ball), ball_bouncing_z.xml and ball_bouncing_yz.xml.

     Chain (Barrett-WAM-like): shoulder yaw (z), shoulder pitch (x), upper-arm roll (z), elbow (x),
     wrist roll (forearm axis y), wrist pitch (x), flange spin (flange axis). At the nominal joints
     q0 = (0, 0, 0, pi/2, 0, 0, -pi/2) the upper arm hangs down, the forearm points along -y, and a
     0.06 m flange points up with the racket face level: the last joint only spins the disc
     (a racket face perpendicular to the last axis is level only if that axis is vertical).
     World frame: the racket centre sits at (0, -0.545, -0.9), 0.2 m below the ball's start.

     Tracking: position actuators (kp, kv) with gravcomp on every link, so a desired joint
     trajectory is played as a precomputed control sequence (the whole episode runs in C). -->
<mujoco model="ball_bouncing_arm">
  <compiler angle="radian" autolimits="true"/>
  <!-- 500 Hz as [TH]; implicitfast keeps the stiff position servos stable; autoreset off so that
       an unstable simulation shows as NaN in the state (the task ends that episode). -->
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81">
    <flag autoreset="disable"/>
  </option>
  <default>
    <joint type="hinge" damping="0.5" limited="false"/>
    <geom contype="0" conaffinity="0" rgba="0.55 0.58 0.62 1"/>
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
    <light name="top" pos="0 -0.5 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -1.6" size="3 3 0.1" material="floor"/>
    <camera name="side" pos="0.85 -0.42 -0.72" xyaxes="0 1 0 -0.1 0 1" fovy="45"/>
    <camera name="front" pos="0 -1.45 -0.65" xyaxes="1 0 0 0 0.15 1" fovy="45"/>
    <geom name="base" type="cylinder" pos="0 -0.245 -0.31" size="0.08 0.1" rgba="0.3 0.3 0.33 1"/>
    <body name="shoulder_yaw_link" pos="0 -0.245 -0.41" gravcomp="1">
      <joint name="shoulder_yaw" axis="0 0 1" armature="0.1"/>
      <inertial pos="0 0 0" mass="4" diaginertia="0.03 0.03 0.03"/>
      <geom type="sphere" size="0.07"/>
      <body name="shoulder_pitch_link" gravcomp="1">
        <joint name="shoulder_pitch" axis="1 0 0" armature="0.1"/>
        <inertial pos="0 0 -0.1" mass="2" diaginertia="0.02 0.02 0.005"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.05"/>
        <body name="upper_arm_link" gravcomp="1">
          <joint name="upper_arm_roll" axis="0 0 1" armature="0.05"/>
          <inertial pos="0 0 -0.35" mass="3.9" diaginertia="0.08 0.08 0.008"/>
          <geom type="capsule" fromto="0 0 -0.2 0 0 -0.55" size="0.04"/>
          <body name="forearm_link" pos="0 0 -0.55" gravcomp="1">
            <!-- about -x, so that +pi/2 swings the hanging forearm to -y -->
            <joint name="elbow" axis="-1 0 0" armature="0.05"/>
            <inertial pos="0 0 -0.15" mass="1.5" diaginertia="0.012 0.012 0.002"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>
            <!-- forearm along its local -z, so the wrist roll turns about the forearm axis -->
            <body name="wrist_roll_link" pos="0 0 -0.3" gravcomp="1">
              <joint name="wrist_roll" axis="0 0 1" armature="0.01"/>
              <inertial pos="0 0 0" mass="0.4" diaginertia="0.0005 0.0005 0.0005"/>
              <geom type="sphere" size="0.03"/>
              <body name="wrist_pitch_link" gravcomp="1">
                <joint name="wrist_pitch" axis="1 0 0" armature="0.01"/>
                <inertial pos="0 -0.03 0" mass="0.4" diaginertia="0.0005 0.0005 0.0005"/>
                <!-- the flange points along local -y: up in the world at q0 -->
                <geom type="capsule" fromto="0 0 0 0 -0.06 0" size="0.015"/>
                <body name="racket" pos="0 -0.06 0" zaxis="0 -1 0" gravcomp="1">
                  <joint name="flange_spin" axis="0 0 1" armature="0.005"/>
                  <inertial pos="0 0 0" mass="0.1" diaginertia="0.00015 0.00015 0.0003"/>
                  <site name="racket_centre" pos="0 0 0" size="0.005"/>
                  <geom name="racket_face" type="cylinder" size="0.075 0.005" rgba="0.75 0.12 0.1 1"/>
                  <!-- a thicker collision disc below the face, top faces aligned: fast impacts
                       cannot push the ball through a thin disc's mid-plane -->
                  <geom name="racket" type="cylinder" pos="0 0 -0.02" size="0.075 0.025" contype="1" conaffinity="1"
                        group="3" rgba="0 0 0 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder_yaw" joint="shoulder_yaw" kp="800" kv="40"/>
    <position name="shoulder_pitch" joint="shoulder_pitch" kp="800" kv="40"/>
    <position name="upper_arm_roll" joint="upper_arm_roll" kp="200" kv="10"/>
    <position name="elbow" joint="elbow" kp="400" kv="20"/>
    <position name="wrist_roll" joint="wrist_roll" kp="50" kv="2"/>
    <position name="wrist_pitch" joint="wrist_pitch" kp="50" kv="2"/>
    <position name="flange_spin" joint="flange_spin" kp="20" kv="1"/>
  </actuator>
</mujoco>
