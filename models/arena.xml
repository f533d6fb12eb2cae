<!-- swarmsim arena: a floor over [0, L] x [0, L] and four walls just outside it.
     Sizes here are for L = 1; swarmsim.world.Arena rescales them with MjSpec for any L.
     Each wall is its own static body: MuJoCo's broadphase then prunes wall-agent pairs
     far cheaper than with all walls on the world body (see README, "Performance"). -->
<mujoco model="arena">
  <option timestep="0.025" gravity="0 0 0"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.87 0.9" rgb2="0.78 0.8 0.84" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <material name="wall" rgba="0.35 0.37 0.42 1"/>
  </asset>
  <default>
    <default class="wall">
      <!-- contype 2 / conaffinity 1: walls collide with agents (contype 1, conaffinity 3), never with each other. -->
      <geom type="box" material="wall" contype="2" conaffinity="1"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0.5 0.5 5" dir="0 0 -1" directional="true"/>
    <!-- The floor is only seen, never touched: vehicles move on planar joints. -->
    <geom name="floor" type="plane" pos="0.5 0.5 0" size="0.5 0.5 0.05" material="grid" contype="0" conaffinity="0"/>
    <body name="wall_south" pos="0.5 -0.1 0.15"><geom class="wall" name="wall_south" size="0.7 0.1 0.15"/></body>
    <body name="wall_north" pos="0.5 1.1 0.15"><geom class="wall" name="wall_north" size="0.7 0.1 0.15"/></body>
    <body name="wall_west" pos="-0.1 0.5 0.15"><geom class="wall" name="wall_west" size="0.1 0.5 0.15"/></body>
    <body name="wall_east" pos="1.1 0.5 0.15"><geom class="wall" name="wall_east" size="0.1 0.5 0.15"/></body>
  </worldbody>
</mujoco>
