<!-- policysearch: ball bouncing, the ball restricted to the y-z plane (the [TH] 2-D case, x fixed).
     Everything else as ball_bouncing.xml. -->
<mujoco model="ball_bouncing_yz">
  <include file="ball_bouncing_arm.xml"/>
  <worldbody>
    <body name="ball" pos="0 -0.545 -0.7">
      <joint name="ball_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="ball_z" type="slide" axis="0 0 1" damping="0"/>
      <geom name="ball" type="sphere" size="0.02" mass="0.0027" contype="1" conaffinity="1" priority="1"
            solref="-40000 -12" condim="3" friction="0.2 0.005 0.0001" rgba="1 0.55 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
