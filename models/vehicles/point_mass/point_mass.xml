<!-- point_mass: the paper's vehicle (Eq. 10-11). A planar body of mass 1 on two slide
     joints (world x and y), driven by one force motor per axis. No physical damping:
     the paper's self-propulsion and drag (alpha - beta|v|^2) v are terms of the control law.
     See README.md beside this file for the vehicle contract. -->
<mujoco model="point_mass">
  <default>
    <default class="point_mass">
      <joint type="slide" damping="0" armature="0" limited="false"/>
      <!-- A sphere collides far more cheaply than a cylinder when agents bunch up. -->
      <geom type="sphere" size="0.1" mass="1" contype="1" conaffinity="3" condim="3" friction="0.2 0 0" rgba="0.2 0.5 0.9 1"/>
      <motor ctrllimited="true" ctrlrange="-50 50" gear="1"/>
    </default>
  </default>
  <custom>
    <!-- Names the controllers/ adapter that turns a desired planar force into this vehicle's controls. -->
    <text name="swarmsim_adapter" data="holonomic"/>
    <text name="swarmsim_description" data="the paper's vehicle: a unit point mass, one force motor per world axis (holonomic, no drag)"/>
  </custom>
  <worldbody>
    <body name="base" pos="0 0 0.1" childclass="point_mass">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <geom name="hull"/>
      <site name="sensor" pos="0 0 0.1" size="0.02"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" class="point_mass"/>
    <motor name="fy" joint="y" class="point_mass"/>
  </actuator>
</mujoco>
