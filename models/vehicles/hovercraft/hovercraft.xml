<!-- hovercraft: a heavier craft on an air cushion (see README.md). Planar joints of the
     vehicle contract (slide x, slide y, hinge yaw on body `base`); linear air/skirt drag is
     physical (joint damping, integrated implicitly by MuJoCo's Euler); three body-fixed
     thrusters with hard limits: a reversible rear fan (`surge`, weaker in reverse), a bow
     thruster (`sway`, weaker still) and a rudder moment (`turn`). -->
<mujoco model="hovercraft">
  <default>
    <default class="hovercraft">
      <!-- Linear drag c = 0.8 per axis: drift time constant m / c = 2.5 time units. -->
      <joint type="slide" damping="0.8" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2" density="0"/>
      <site size="0.01" group="3"/>
      <motor ctrllimited="true" forcelimited="true"/>
      <default class="hovercraft_hull">
        <!-- The one collision geom: a sphere collides far more cheaply than a cylinder. -->
        <geom type="sphere" size="0.12" contype="1" conaffinity="3" condim="3" friction="0.2 0 0" group="0"
              rgba="0.2 0.7 0.6 0.25"/>
      </default>
    </default>
  </default>
  <custom>
    <!-- Names the controllers/ adapter that turns a desired planar force into this vehicle's controls. -->
    <text name="swarmsim_adapter" data="hovercraft"/>
    <text name="swarmsim_description" data="hovercraft, mass 2: physical linear drag, body-fixed surge/sway thrusters and rudder that saturate"/>
  </custom>
  <worldbody>
    <body name="base" pos="0 0 0.04" childclass="hovercraft">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0.05"/>
      <!-- Mass 2 at the centre; yaw inertia of a uniform disc of radius 0.12 (m r^2 / 2). -->
      <inertial pos="0 0 0" mass="2" diaginertia="0.0072 0.0072 0.0144"/>
      <geom name="skirt" type="cylinder" size="0.12 0.02" pos="0 0 -0.02" rgba="0.2 0.7 0.6 1"/>
      <geom name="fan" type="cylinder" size="0.035 0.008" pos="-0.07 0 0.06" euler="0 90 0" rgba="0.3 0.3 0.35 1"/>
      <geom name="bow" type="box" size="0.015 0.03 0.012" pos="0.08 0 0.042" rgba="1 0.9 0.2 1"/>
      <!-- All thrust acts through the centre of mass (no coupling of surge/sway into yaw). -->
      <site name="thrust" pos="0 0 0"/>
      <site name="sensor" pos="0 0 0.06" size="0.015" group="0" rgba="0.2 0.8 0.2 1"/>
      <geom name="hull" class="hovercraft_hull"/>
    </body>
  </worldbody>
  <actuator>
    <!-- Rear fan along the heading: 8 forward, 4 in reverse (a fan pushes better than it pulls). -->
    <motor name="surge" site="thrust" gear="1 0 0 0 0 0" class="hovercraft" ctrlrange="-4 8" forcerange="-4 8"/>
    <!-- Bow thruster across the heading. -->
    <motor name="sway" site="thrust" gear="0 1 0 0 0 0" class="hovercraft" ctrlrange="-3 3" forcerange="-3 3"/>
    <!-- Rudder / differential-fan yaw moment. -->
    <motor name="turn" joint="yaw" gear="1" class="hovercraft" ctrlrange="-0.3 0.3" forcerange="-0.3 0.3"/>
  </actuator>
</mujoco>
