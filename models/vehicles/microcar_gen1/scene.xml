<!-- A generation-1 microcar on a floor, for `python -m mujoco.viewer --mjcf models/vehicles/microcar_gen1/scene.xml`
     (drag `drive` to 2 and `steer` to -4, 0 or 4 to drive it; `tyre` is passive). -->
<mujoco model="microcar_gen1 scene">
  <include file="microcar_gen1.xml"/>
  <option timestep="0.01" gravity="0 0 0"/>
  <statistic center="0 0 0" extent="0.6"/>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.87 0.9" rgb2="0.78 0.8 0.84" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="4 4" texuniform="true"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="grid" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
