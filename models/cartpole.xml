<!--
  Cart-pole of Florian's corrected Barto model (RoMPLA paper, eqs. 5-6, ref. [13]).

  Every physical constant and limit of the system is written here and only here; rompla reads them
  back from MjModel at run time.

  - cart 1.0 kg on a frictional slider (Coulomb friction force mu_c = 0.0005 N -> frictionloss),
    rail |x| <= 2.4 m (slider range)
  - pole: uniform rod, 0.1 kg, half-length l = 0.5 m; the inertia about its centre is m l^2 / 3,
    which is what makes eq. 5's 4/3 l term exact, so it is given explicitly rather than from a geom
  - passive hinge with viscous friction mu_p = 2e-6 N m s (damping); theta = 0 is upright and a
    positive theta leans the pole towards +x (rotation about +y)
  - one motor on the slider, |F| <= 10 N
  - RK4 at 5 ms; the control period (20 ms = 4 physics steps) is the custom numeric below
-->
<mujoco model="cartpole">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="RK4" gravity="0 0 -9.8">
    <flag contact="disable"/>
  </option>

  <custom>
    <numeric name="rompla_frame_skip" data="4"/>
  </custom>

  <default>
    <geom contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <light name="light" pos="0 0 6"/>
    <geom name="floor" type="plane" pos="0 0 -0.3" size="4 2 0.1" rgba=".3 .3 .35 1"/>
    <geom name="rail" type="capsule" fromto="-2.4 0 0  2.4 0 0" size="0.02" rgba=".6 .6 .6 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" range="-2.4 2.4" frictionloss="0.0005"
             damping="0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1" rgba=".7 .5 .3 1"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0.000002"/>
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.00833333333333 0.00833333333333 1e-6"/>
        <geom name="pole" type="capsule" fromto="0 0 0  0 0 1.0" size="0.02" rgba=".5 .7 .9 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="slider" gear="1" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
