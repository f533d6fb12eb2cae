<!-- microcar_gen1: the generation-1 testbed car (issue 16, see README.md): a toy RC car with three
     steering states and a single speed. Planar joints of the vehicle contract (slide x, slide y, hinge
     yaw on body `base`, whose origin is the centre of the rear axle). Two servos take the car's discrete
     commands: `drive`, a forward-speed servo at the axle (target 0 or the single speed 2), and `steer`, a
     yaw-rate servo (target -4, 0 or 4: full lock right, straight, full lock left at that speed); the
     microcar's lateral "tyre" at the axle keeps it from moving sideways. -->
<mujoco model="microcar_gen1">
  <default>
    <default class="microcar_gen1">
      <!-- Rolling resistance on x, y (and tyre scrub on yaw, below), as the microcar's. -->
      <joint type="slide" damping="0.1" armature="0" limited="false"/>
      <geom contype="0" conaffinity="0" group="2" density="0"/>
      <site size="0.01" group="3"/>
      <default class="microcar_gen1_wheel">
        <geom type="cylinder" size="0.025 0.008" euler="90 0 0" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="microcar_gen1_tyre">
        <!-- The microcar's tyre: -k v_lat at the axle, k = 60 (k dt / m = 1.5 at dt = 0.025), grip <= 20. -->
        <general gear="0 1 0 0 0 0" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 -60"
                 ctrllimited="false" forcelimited="true" forcerange="-20 20"/>
      </default>
      <default class="microcar_gen1_hull">
        <geom type="sphere" size="0.12" contype="1" conaffinity="3" condim="3" friction="0.2 0 0" priority="1"
              group="0" rgba="0.2 0.5 0.9 0.2"/>
      </default>
    </default>
  </default>
  <custom>
    <text name="swarmsim_adapter" data="discrete_steering"/>
    <text name="swarmsim_description" data="generation-1 testbed car: three steering states (yaw-rate servo steer), one speed (speed servo drive), no sideways motion"/>
  </custom>
  <worldbody>
    <body name="base" pos="0 0 0.035" childclass="microcar_gen1">
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0.005"/>
      <!-- Mass 1 on the axle; the microcar's chassis and yaw inertia about the axle. -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.00133 0.0103 0.0113"/>
      <geom name="chassis" type="box" size="0.14 0.045 0.015" pos="0.06 0 0.005" rgba="0.2 0.5 0.9 1"/>
      <geom name="nose" type="box" size="0.01 0.05 0.01" pos="0.19 0 0" rgba="1 0.9 0.2 1"/>
      <geom name="wheel_left" class="microcar_gen1_wheel" pos="0 0.055 -0.01"/>
      <geom name="wheel_right" class="microcar_gen1_wheel" pos="0 -0.055 -0.01"/>
      <geom name="front_left" class="microcar_gen1_wheel" pos="0.2 0.055 -0.01"/>
      <geom name="front_right" class="microcar_gen1_wheel" pos="0.2 -0.055 -0.01"/>
      <site name="axle" pos="0 0 -0.035"/>
      <!-- The tracker's marker over the chassis centre: the tracked point, where the (virtual) sensor reads. -->
      <site name="sensor" pos="0.06 0 0.03" size="0.015" group="0" rgba="0.2 0.8 0.2 1"/>
      <geom name="hull" class="microcar_gen1_hull" pos="0.06 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <!-- Forward-speed servo: force kv (ctrl - v) along the heading at the axle; kv = 10 (time constant 0.1,
         kv dt / m = 0.25), |force| <= 4 (0 to the single speed 2 in about 0.5). -->
    <velocity name="drive" site="axle" gear="1 0 0 0 0 0" kv="10" ctrllimited="true" ctrlrange="0 2"
              forcelimited="true" forcerange="-4 4"/>
    <!-- Yaw-rate servo: torque kv (ctrl - w); kv = 0.226 (time constant I / kv = 0.05, kv dt / I = 0.5),
         |torque| <= 0.2 (0 to the full-lock rate 4 in about 0.25). ctrlrange -4 4: radius 2 / 4 = 0.5. -->
    <velocity name="steer" joint="yaw" kv="0.226" ctrllimited="true" ctrlrange="-4 4"
              forcelimited="true" forcerange="-0.2 0.2"/>
    <general name="tyre" site="axle" class="microcar_gen1_tyre"/>
  </actuator>
</mujoco>
