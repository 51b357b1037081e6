<!--
  A uniform rod of mass m and length l on a hinge at the origin: the MuJoCo twin of
  Gymnasium Pendulum-v1 (see vcnode/systems/mujoco_pendulum.py, which changes g, m, l at
  run time and owns the integrator settings).

  Nominal values here: g = 10 m/s², m = 1 kg, l = 1 m.
  theta = 0 is upright (the rod points along +z); the hinge axis is +y, so a positive
  theta tips the rod towards +x. Seen from the camera (on +y, looking at -y) theta grows
  counter-clockwise.
  Dynamics come only from the <inertial> element (a uniform rod: inertia m l²/12 about
  the centre of mass, m l²/3 about the pivot); the capsule is massless and for looks.
-->
<mujoco model="vcnode-pendulum">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.05" gravity="0 0 -10" integrator="Euler"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.84 0.84 0.86"
             width="256" height="256"/>
    <material name="backdrop" texture="grid" texrepeat="8 8" specular="0" shininess="0" reflectance="0"/>
    <material name="rod" rgba="0.80 0.30 0.20 1"/>
    <material name="axle" rgba="0.20 0.20 0.25 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0 4 4" dir="0 -1 -1" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <camera name="front" pos="0 5.2 0" xyaxes="-1 0 0 0 0 1" fovy="45"/>
    <!-- a vertical backdrop behind the pendulum (normal +y), no collisions -->
    <geom name="backdrop" type="plane" pos="0 -0.4 0" zaxis="0 1 0" size="4 4 0.1"
          material="backdrop" contype="0" conaffinity="0"/>
    <geom name="axle" type="cylinder" pos="0 0 0" zaxis="0 1 0" size="0.06 0.05"
          material="axle" contype="0" conaffinity="0" mass="0"/>

    <body name="pole" pos="0 0 0">
      <joint name="hinge" type="hinge" axis="0 1 0" pos="0 0 0" damping="0"/>
      <inertial pos="0 0 0.5" mass="1" diaginertia="0.0833333333333333 0.0833333333333333 1e-9"/>
      <!-- capsule along the body's z axis, centred at l/2 with half-length l/2 -->
      <geom name="rod" type="capsule" pos="0 0 0.5" size="0.05 0.5" material="rod"
            contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
