<!-- policysearch: ball bouncing, a free ball (3-D). The arm and racket: ball_bouncing_arm.xml.
     Ball r = 0.02 m, 2.7 g (a ping-pong ball), released at rest at (0, -0.545, -0.7), 0.2 m above
     the racket centre. Restitution through a negative solref ("-stiffness -damping"), which the
     ball's priority makes govern its contacts: e ~ exp(-pi b / (2 sqrt(k))) = 0.89 here. -->
<mujoco model="ball_bouncing">
  <include file="ball_bouncing_arm.xml"/>
  <worldbody>
    <body name="ball" pos="0 -0.545 -0.7">
      <freejoint name="ball"/>
      <geom name="ball" type="sphere" size="0.02" mass="0.0027" contype="1" conaffinity="1" priority="1"
            solref="-40000 -12" condim="3" friction="0.2 0.005 0.0001" rgba="1 0.55 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
