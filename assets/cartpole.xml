<!--
  A cart on a frictionless rail with a uniform pole on a frictionless hinge: the MuJoCo twin
  of Gymnasium's CartPole (see vcnode/systems/mujoco_cartpole.py, which changes g, m_cart,
  m_pole and l at run time and owns the integrator settings).

  Nominal values here (Gymnasium's): g = 9.8 m/s², m_cart = 1 kg, m_pole = 0.1 kg, and the
  pole's HALF-length l = 0.5 m (the pole is 2 l = 1 m long, as in Gymnasium).
  x grows to the right (+x); theta = 0 is the pole upright (along +z); the hinge axis is +y,
  so a positive theta tips the pole towards +x. The camera sits on -y looking at +y, so in
  the image x grows to the right and a positive theta leans the pole to the right.
  Dynamics come only from the <inertial> elements: the cart a point mass on the slider, the
  pole a uniform rod (centre of mass l above the pivot, inertia m l²/3 about it, 4/3 m l²
  about the pivot, which is what Gymnasium's 4/3 stands for). The geoms are massless, for
  looks, and collide with nothing. The pivot sits 0.12 m in front of the cart (-y), along the
  hinge axis, which changes no dynamics. The rail is drawn over the track, ±2.4 m; the slider
  itself is unlimited, as in Gymnasium.
-->
<mujoco model="vcnode-cartpole">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.02" gravity="0 0 -9.8" integrator="Euler"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.84 0.84 0.86"
             width="256" height="256"/>
    <material name="backdrop" texture="grid" texrepeat="8 8" specular="0" shininess="0" reflectance="0"/>
    <material name="pole" rgba="0.80 0.30 0.20 1"/>
    <material name="cart" rgba="0.25 0.40 0.70 1"/>
    <material name="rail" rgba="0.20 0.20 0.25 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0 -4 4" dir="0 1 -1" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <camera name="front" pos="0 -6.5 0.5" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <!-- a vertical backdrop behind the cart-pole (normal -y), no collisions -->
    <geom name="backdrop" type="plane" pos="0 0.5 0" zaxis="0 -1 0" size="6 6 0.1"
          material="backdrop" contype="0" conaffinity="0"/>
    <geom name="rail" type="box" pos="0 0.05 -0.12" size="2.4 0.02 0.02"
          material="rail" contype="0" conaffinity="0" mass="0"/>
    <geom name="stop_left" type="box" pos="-2.45 0.05 -0.07" size="0.03 0.03 0.08"
          material="rail" contype="0" conaffinity="0" mass="0"/>
    <geom name="stop_right" type="box" pos="2.45 0.05 -0.07" size="0.03 0.03 0.08"
          material="rail" contype="0" conaffinity="0" mass="0"/>

    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" pos="0 0 0" damping="0"/>
      <inertial pos="0 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="cart" type="box" size="0.2 0.08 0.1" material="cart"
            contype="0" conaffinity="0" mass="0"/>

      <body name="pole" pos="0 -0.12 0">
        <joint name="hinge" type="hinge" axis="0 1 0" pos="0 0 0" damping="0"/>
        <!-- a uniform rod of length 2 l: centre of mass at l, inertia m (2l)²/12 = m l²/3 -->
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.00833333333333333 0.00833333333333333 1e-9"/>
        <geom name="pole" type="capsule" pos="0 0 0.5" size="0.03 0.5" material="pole"
              contype="0" conaffinity="0" mass="0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="slider" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
