<!-- policysearch: ball bouncing, the ball restricted to z (the [TH] 1-D case); frictionless contact.
     Everything else as ball_bouncing.xml. -->
<mujoco model="ball_bouncing_z">
  <include file="ball_bouncing_arm.xml"/>
  <worldbody>
    <body name="ball" pos="0 -0.545 -0.7">
      <joint name="ball_z" type="slide" axis="0 0 1" damping="0"/>
      <geom name="ball" type="sphere" size="0.02" mass="0.0027" contype="1" conaffinity="1" priority="1"
            solref="-40000 -12" condim="1" rgba="1 0.55 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
