<!-- microcar: a small differential-drive car that cannot move sideways (see README.md).
     Planar joints of the vehicle contract (slide x, slide y, hinge yaw on body `base`, whose
     origin is the centre of the drive axle); the two wheels push along the car's heading
     through site transmissions at the wheel contact points, and a lateral "tyre" actuator at
     the axle, whose force is -k times the axle's sideways velocity in the car's own frame,
     makes the car nonholonomic: MuJoCo applies it every physics step, without contacts. -->
<mujoco model="microcar">
  <default>
    <default class="microcar">
      <!-- Rolling resistance on x, y (and tyre scrub on yaw, below): viscous, integrated implicitly by MuJoCo's Euler. -->
      <joint type="slide" damping="0.1" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2" density="0"/>
      <site size="0.01" group="3"/>
      <default class="microcar_wheel">
        <geom type="cylinder" size="0.025 0.008" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
        <!-- Wheel drive force along the heading: control = force (gear 1), |force| <= 3. -->
        <motor gear="1 0 0 0 0 0" ctrllimited="true" ctrlrange="-3 3" forcelimited="true" forcerange="-3 3"/>
      </default>
      <default class="microcar_tyre">
        <!-- Passive lateral tyre force -k v_lat at the axle, k = 60: k dt / m = 1.5 at the arena's
             dt = 0.025 (0.6 at dt = 0.01), below 2, so stable under Euler's explicit actuator force for any
             dt < 2 m / k = 0.033. No gain on ctrl; affine bias on the actuator velocity, which is the axle's
             sideways velocity. Grip limit |force| <= 20 ~ mu m g. -->
        <general gear="0 1 0 0 0 0" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 -60"
                 ctrllimited="false" forcelimited="true" forcerange="-20 20"/>
      </default>
      <default class="microcar_hull">
        <!-- The one collision geom: a sphere collides far more cheaply than a box when agents bunch up.
             priority 1: its condim/friction (a low-friction bumper) win over the walls' friction of 1,
             which would otherwise pin a car nosed into a wall. -->
        <geom type="sphere" size="0.12" contype="1" conaffinity="3" condim="3" friction="0.2 0 0" priority="1"
              group="0" rgba="0.9 0.4 0.1 0.2"/>
      </default>
    </default>
  </default>
  <custom>
    <!-- Names the controllers/ adapter that turns a desired planar force into this vehicle's controls. -->
    <text name="swarmsim_adapter" data="differential"/>
    <text name="swarmsim_description" data="nonholonomic micro-car: differential drive (wheel forces left, right), no sideways motion (lateral tyre force)"/>
  </custom>
  <worldbody>
    <body name="base" pos="0 0 0.035" childclass="microcar">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0.005"/>
      <!-- Mass 1 (the paper's unit mass) centred on the axle (motors and battery sit over it);
           yaw inertia of the uniform 0.28 x 0.12 chassis about the axle. -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.00133 0.0103 0.0113"/>
      <geom name="chassis" type="box" size="0.14 0.045 0.015" pos="0.06 0 0.005" rgba="0.9 0.4 0.1 1"/>
      <geom name="nose" type="box" size="0.01 0.05 0.01" pos="0.19 0 0" rgba="1 0.9 0.2 1"/>
      <geom name="wheel_left" class="microcar_wheel" pos="0 0.055 -0.01"/>
      <geom name="wheel_right" class="microcar_wheel" pos="0 -0.055 -0.01"/>
      <!-- Wheel contact points (track b = 0.12) and the axle centre. -->
      <site name="wheel_left" pos="0 0.06 -0.035"/>
      <site name="wheel_right" pos="0 -0.06 -0.035"/>
      <site name="axle" pos="0 0 -0.035"/>
      <!-- The sensor, at the nose: the point the adapter steers, d = 0.2 ahead of the axle. -->
      <site name="sensor" pos="0.2 0 0.02" size="0.015" group="0" rgba="0.2 0.8 0.2 1"/>
      <geom name="hull" class="microcar_hull" pos="0.06 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="left" site="wheel_left" class="microcar_wheel"/>
    <motor name="right" site="wheel_right" class="microcar_wheel"/>
    <general name="tyre" site="axle" class="microcar_tyre"/>
  </actuator>
</mujoco>
