<!-- Shore winch: a drum on a base with a fairlead. The body frame origin is the fairlead
     exit point, the cable's upper end s = l(t); the drum sits 0.6 m behind and 0.4 m below it.
     The winch is static (welded to the world); pay-out is modelled in the cable (a variable
     top segment next to the fairlead, tetherlab.solvers._mujoco_tether). Visual only: no mass,
     no contact. -->
<mujoco model="winch">
  <worldbody>
    <body name="frame">
      <site name="fairlead" pos="0 0 0" size="0.03" rgba="1 1 0 1"/>
      <geom name="fairlead_ring" type="cylinder" pos="0 0 0" size="0.06 0.03" rgba="0.9 0.8 0.1 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="arm" type="capsule" fromto="0 0 0 0 0.6 -0.4" size="0.03" rgba="0.5 0.5 0.5 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="drum" type="cylinder" pos="0 0.6 -0.4" euler="0 90 0" size="0.25 0.30" rgba="0.3 0.3 0.6 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="base" type="box" pos="0 0.6 -0.75" size="0.40 0.40 0.10" rgba="0.4 0.4 0.4 1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>
</mujoco>
