<!--
  Planar double-pendulum robot leg (Farid & Jungers, section 6.2), used by na_envs/Leg-v0.

  Hip at the world origin; both hinges turn about the world -y axis, so that a positive joint
  angle moves the foot towards +x. Angles are measured from the downward vertical (eq. 54):
      x_e = L1 sin q1 + L2 sin(q1 + q2),   z_e = L1 cos q1 + L2 cos(q1 + q2)   (z_e points DOWN),
  so q = 0 hangs straight down (stable equilibrium, x_e = 0, z_e = 0.372 m).

  L1 = 0.2 m, L2 = 0.172 m; point masses m1 = 0.211 kg (knee) and m2 = 0.141 kg (foot), each an
  <inertial> with a negligible rotational inertia (1e-7 kg m^2); the capsule/sphere geoms are visual
  only (no mass, no contacts). Joint damping 0.005 N m s/rad on both joints. Motors: gear 1,
  tau1 in [-0.15, 0.15] N m (hip), tau2 in [-0.06, 0.06] N m (knee) - twice the chirp amplitudes
  of the paper's identification experiment. Timestep 1 ms, MuJoCo's semi-implicit Euler integrator
  (joint damping integrated implicitly). The world site "target" only marks the task's target
  (the env moves it); no contacts.
-->
<mujoco model="na_leg">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.001" gravity="0 0 -9.8" integrator="Euler">
    <flag contact="disable"/>
  </option>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <global offwidth="320" offheight="240"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 -1 0" damping="0.005" limited="false"/>
    <geom contype="0" conaffinity="0" group="0"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="1 1 1" rgb2="1 1 1" width="8" height="8"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 -1 0.5" dir="0 1 -0.5" directional="true"/>
    <camera name="side" pos="0 -0.9 -0.18" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <site name="target" type="sphere" pos="0 0 -0.372" size="0.01" rgba="0.2 0.8 0.3 0.6"/>
    <geom name="mount" type="box" size="0.06 0.01 0.01" pos="0 0 0.012" rgba="0.3 0.3 0.3 1"/>
    <body name="thigh" pos="0 0 0">
      <joint name="q1"/>
      <inertial pos="0 0 -0.2" mass="0.211" diaginertia="1e-7 1e-7 1e-7"/>
      <geom name="thigh" type="capsule" fromto="0 0 0 0 0 -0.2" size="0.008" rgba="0.2 0.4 0.8 1"/>
      <geom name="knee" type="sphere" pos="0 0 -0.2" size="0.015" rgba="0.8 0.3 0.2 1"/>
      <body name="shank" pos="0 0 -0.2">
        <joint name="q2"/>
        <inertial pos="0 0 -0.172" mass="0.141" diaginertia="1e-7 1e-7 1e-7"/>
        <geom name="shank" type="capsule" fromto="0 0 0 0 0 -0.172" size="0.007" rgba="0.2 0.6 0.4 1"/>
        <site name="foot" pos="0 0 -0.172" size="0.012" rgba="0.9 0.7 0.1 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="q1" gear="1" ctrllimited="true" ctrlrange="-0.15 0.15"/>
    <motor name="tau2" joint="q2" gear="1" ctrllimited="true" ctrlrange="-0.06 0.06"/>
  </actuator>
</mujoco>
