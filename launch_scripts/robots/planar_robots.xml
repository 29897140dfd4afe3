<!-- Five planar robots for the players of a networked game (launch_scripts/mujoco_robots.py).
     Each robot i is a body `robot_<i>` on two slide joints (`robot_<i>_x`, `robot_<i>_y`) with
     mass, viscous damping and Coulomb friction, driven by two velocity actuators
     (`robot_<i>_vx`, `robot_<i>_vy`): force = kv (command - velocity), the command saturated at
     ctrlrange and the force at forcerange. The robots do not collide (an equilibrium may put
     several at one point): they stand for the players' positions, not for their bodies.
     Change anything here; the node reads the names above and nothing of the game.
     Units: SI (m, kg, s, N). -->
<mujoco model="planar_robots">
  <option timestep="0.001" gravity="0 0 0" integrator="implicitfast"/>
  <default>
    <joint type="slide" damping="1.0" frictionloss="0.3"/>
    <geom type="cylinder" size="0.25 0.05" mass="3.0" contype="0" conaffinity="0" rgba="0.2 0.5 0.8 1"/>
    <velocity kv="200" ctrllimited="true" ctrlrange="-10 10" forcelimited="true" forcerange="-500 500"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="25 25 0.1" rgba="0.9 0.9 0.9 1"/>
    <body name="robot_1" pos="0 0 0.05">
      <joint name="robot_1_x" axis="1 0 0"/>
      <joint name="robot_1_y" axis="0 1 0"/>
      <geom rgba="0.12 0.47 0.71 1"/>
    </body>
    <body name="robot_2" pos="0 0 0.05">
      <joint name="robot_2_x" axis="1 0 0"/>
      <joint name="robot_2_y" axis="0 1 0"/>
      <geom rgba="1.0 0.5 0.05 1"/>
    </body>
    <body name="robot_3" pos="0 0 0.05">
      <joint name="robot_3_x" axis="1 0 0"/>
      <joint name="robot_3_y" axis="0 1 0"/>
      <geom rgba="0.17 0.63 0.17 1"/>
    </body>
    <body name="robot_4" pos="0 0 0.05">
      <joint name="robot_4_x" axis="1 0 0"/>
      <joint name="robot_4_y" axis="0 1 0"/>
      <geom rgba="0.84 0.15 0.16 1"/>
    </body>
    <body name="robot_5" pos="0 0 0.05">
      <joint name="robot_5_x" axis="1 0 0"/>
      <joint name="robot_5_y" axis="0 1 0"/>
      <geom rgba="0.58 0.4 0.74 1"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="robot_1_vx" joint="robot_1_x"/>
    <velocity name="robot_1_vy" joint="robot_1_y"/>
    <velocity name="robot_2_vx" joint="robot_2_x"/>
    <velocity name="robot_2_vy" joint="robot_2_y"/>
    <velocity name="robot_3_vx" joint="robot_3_x"/>
    <velocity name="robot_3_vy" joint="robot_3_y"/>
    <velocity name="robot_4_vx" joint="robot_4_x"/>
    <velocity name="robot_4_vy" joint="robot_4_y"/>
    <velocity name="robot_5_vx" joint="robot_5_x"/>
    <velocity name="robot_5_vy" joint="robot_5_y"/>
  </actuator>
</mujoco>
