<!-- A torque-limited pendulum: a 0.5 m rod of 0.5 kg on a motorised hinge, upright at hinge = 0.
     Its motor gives at most 0.8 N m against gravity's 1.2 N m, so it cannot lift the rod
     straight up from hanging: it has to pump. -->
<mujoco model="pendulum">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <custom>
    <!-- Physics steps per control period: 5 x 10 ms = a 50 ms control period. -->
    <numeric name="rompla_frame_skip" data="5"/>
  </custom>
  <worldbody>
    <body name="arm">
      <!-- An unlimited hinge: rompla treats it as an angle, wrapped into [-pi, pi). -->
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.03" mass="0.5"/>
    </body>
  </worldbody>
  <actuator>
    <!-- The action bounds: rompla reads them from ctrlrange. -->
    <motor name="torque" joint="hinge" ctrlrange="-0.8 0.8"/>
  </actuator>
</mujoco>
