<!-- A two-link arm in the vertical x-z plane, hanging under gravity: a robot that is not
     one of ecpid's, driven by name (joints, motors, a sensor). Frames REP 103: x forward,
     z up; both hinges turn about +y, so a positive angle lifts the arm forward-up. -->
<mujoco model="two_link_arm">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.01"/>
    <geom type="capsule" size="0.03" rgba="0.3 0.5 0.8 1"/>
    <motor ctrllimited="true" ctrlrange="-30 30"/>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 -1.2" rgba="0.8 0.8 0.8 1"/>
    <body name="base" pos="0 0 0">
      <geom name="base" type="cylinder" size="0.06 0.05" euler="90 0 0" rgba="0.2 0.2 0.2 1"/>
      <body name="upper_arm" pos="0 0 0">
        <joint name="shoulder"/>
        <geom name="upper_arm" fromto="0 0 0 0 0 -0.5" mass="1.0"/>
        <body name="forearm" pos="0 0 -0.5">
          <joint name="elbow"/>
          <geom name="forearm" fromto="0 0 0 0 0 -0.5" mass="1.0" rgba="0.8 0.4 0.2 1"/>
          <site name="hand" pos="0 0 -0.5" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder"/>
    <motor name="elbow_motor" joint="elbow"/>
  </actuator>
  <sensor>
    <jointpos name="elbow_angle" joint="elbow"/>
    <framepos name="hand_position" objtype="site" objname="hand"/>
  </sensor>
</mujoco>
