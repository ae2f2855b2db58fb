<!-- Reactor pool: floor, four walls and a visual water surface at z = 0. The sizes here are
     placeholders; tetherlab.solvers._mujoco_build sets the floor depth (-water_depth) and the
     wall positions from the scenario. The water surface is visual only (no contact, no mass):
     water and air loads come from tetherlab.loads through the passive-force callback
     (tetherlab.solvers._mujoco_loads). -->
<mujoco model="pool">
  <asset>
    <texture name="tiles_tex" type="2d" builtin="checker" rgb1="0.85 0.85 0.8" rgb2="0.7 0.75 0.75" width="256" height="256"/>
    <material name="tiles" texture="tiles_tex" texrepeat="20 20"/>
    <material name="water" rgba="0.2 0.45 0.8 0.25"/>
  </asset>
  <worldbody>
    <light name="light" pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -20" size="40 40 0.1" material="tiles" contype="0" conaffinity="0"/>
    <geom name="wall_xp" type="box" pos="40 0 -10" size="0.2 40 10" rgba="0.75 0.75 0.7 0.3" contype="0" conaffinity="0"/>
    <geom name="wall_xn" type="box" pos="-40 0 -10" size="0.2 40 10" rgba="0.75 0.75 0.7 0.3" contype="0" conaffinity="0"/>
    <geom name="wall_yp" type="box" pos="0 40 -10" size="40 0.2 10" rgba="0.75 0.75 0.7 0.3" contype="0" conaffinity="0"/>
    <geom name="wall_yn" type="box" pos="0 -40 -10" size="40 0.2 10" rgba="0.75 0.75 0.7 0.3" contype="0" conaffinity="0"/>
    <geom name="water_surface" type="box" pos="0 0 -0.001" size="40 40 0.001" material="water" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
