<!-- Open-frame inspection ROV for the reactor-pool tether testbed (tetherlab, M4).

     ASSUMPTIONS (the paper's Table 1 with the vehicle data is missing):
     * frame 0.60 m long (x) x 0.50 m wide (y) x 0.40 m high (z), aluminium tubes + buoyancy block;
     * mass 60 kg in air, principal inertia of a 0.6x0.5x0.4 m box of 60 kg:
       Ixx = m(b^2+h^2)/12 = 2.05, Iyy = m(a^2+h^2)/12 = 2.60, Izz = m(a^2+b^2)/12 = 3.05 kg m^2;
     * displaced volume 0.0600 m^3 (neutrally buoyant in 1000 kg/m^3 water, slightly light in 1006);
       the buoyancy centre is 0.10 m above the mass centre (righting moment);
     * drag: C_d = 1.0 on the projected areas 0.20 (x), 0.24 (y), 0.30 (z) m^2 (tetherlab.loads.rigid_body_hydro).
     These numbers are read by tetherlab.mujoco_env (the free-ROV environment) from the <custom> block below
     (attached with the prefix "rov_"); under prescribed motion (tetherlab.solvers.mujoco_scene) the ROV is welded to its path.

     The body frame origin is the tether attachment point (site "tether_attach"): the cable's
     lower end s = 0 sits there, so the prescribed vehicle path is the path of that point. -->
<mujoco model="rov">
  <custom>
    <numeric name="volume" data="0.060"/>
    <numeric name="buoyancy_offset" data="0 0 0.10"/>
    <numeric name="drag_area" data="0.20 0.24 0.30"/>
    <numeric name="drag_coefficient" data="1.0"/>
  </custom>
  <worldbody>
    <body name="hull">
      <inertial pos="0.30 0 -0.25" mass="60" diaginertia="2.05 2.60 3.05"/>
      <site name="tether_attach" pos="0 0 0" size="0.03" rgba="1 0.2 0.2 1"/>
      <site name="centre" pos="0.30 0 -0.25" size="0.02" rgba="0.2 0.2 1 1"/>
      <geom name="frame_top_l" type="capsule" fromto="0.0 -0.25 -0.05 0.6 -0.25 -0.05" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="frame_top_r" type="capsule" fromto="0.0 0.25 -0.05 0.6 0.25 -0.05" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="frame_bot_l" type="capsule" fromto="0.0 -0.25 -0.45 0.6 -0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="frame_bot_r" type="capsule" fromto="0.0 0.25 -0.45 0.6 0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="post_fl" type="capsule" fromto="0.6 -0.25 -0.05 0.6 -0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="post_fr" type="capsule" fromto="0.6 0.25 -0.05 0.6 0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="post_bl" type="capsule" fromto="0.0 -0.25 -0.05 0.0 -0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="post_br" type="capsule" fromto="0.0 0.25 -0.05 0.0 0.25 -0.45" size="0.02" rgba="0.8 0.8 0.8 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="float" type="box" pos="0.3 0 -0.10" size="0.28 0.22 0.05" rgba="1 0.6 0 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="thruster_l" type="cylinder" pos="0.3 -0.18 -0.35" euler="0 90 0" size="0.05 0.08" rgba="0.2 0.2 0.2 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="thruster_r" type="cylinder" pos="0.3 0.18 -0.35" euler="0 90 0" size="0.05 0.08" rgba="0.2 0.2 0.2 1" mass="0" contype="0" conaffinity="0"/>
      <geom name="camera" type="sphere" pos="0.58 0 -0.30" size="0.05" rgba="0.1 0.1 0.3 1" mass="0" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
