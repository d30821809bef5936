<!--
Pan-tilt camera head for the ecpid testbed.

Frames: REP 103, world +x forward (the head's forward direction at pan = tilt = 0),
+y left, +z up. The pan hinge axis is +z (positive pan turns the view left, toward +y);
the tilt hinge axis is -y (positive tilt raises the view, toward +z). Both axes meet at
the pivot, 1 m above the ground, where the camera head_cam's optical centre sits.

The numbers below are the defaults written out by ecpid.plants.registry (build_model recomputes
every derived value from the named parameters; a test checks this file equals the
defaults). Design and reasoning: docstring of ecpid/plants/pan_tilt.py.

  inertia about the pan axis at tilt 0: 0.3 kg m^2 (paper) = pan link 0.1 + tilt link 0.2
  inertia of the tilt link about the tilt axis: 0.7 kg m^2 (paper)
  joint damping: pan 0.3, tilt 0.7 N m s/rad (paper)
  tilt link 2 kg, centre of mass 2 mm ahead of the tilt axis (holding torque
    m*g*d*cos(tilt) = 0.039 N m at tilt 0); its central inertia Ixx 0.6 != Izz 0.2 makes
    the pan inertia depend on tilt
  torque actuators pan_torque, tilt_torque: +-20 N m
  target: mocap body 10 m ahead of the pivot (scenarios move it)
  timestep 0.001 s, implicitfast
-->
<mujoco model="pan_tilt">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>

  <asset>
    <!-- Small textures: they look the same in renders, and every run copies its model
         (at 256 and 512 px they were 2 MB of each copy). -->
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25"
             width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.37 0.4" rgb2="0.3 0.32 0.35"
             width="128" height="128"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 20" dir="0.2 0.1 -1"/>
    <geom name="ground" type="plane" size="0 0 1" material="grid"/>
    <body name="base">
      <geom name="pedestal" type="cylinder" pos="0 0 0.4" size="0.05 0.4" rgba="0.3 0.3 0.3 1"/>
    </body>

    <body name="pan_link" pos="0 0 1">
      <joint name="pan" type="hinge" axis="0 0 1" damping="0.3" frictionloss="0"/>
      <inertial pos="0 0 0" mass="1.5" diaginertia="0.1 0.1 0.1"/>
      <geom name="yoke" type="box" pos="0 0 -0.12" size="0.06 0.12 0.02" rgba="0.5 0.5 0.5 1"/>
      <body name="tilt_link">
        <joint name="tilt" type="hinge" axis="0 -1 0" damping="0.7" frictionloss="0"/>
        <inertial pos="0.002 0 0" mass="2" diaginertia="0.599996 0.699992 0.199992"/>
        <!-- Housing behind the optical centre, so it never enters the view. -->
        <geom name="housing" type="box" pos="-0.1 0 0" size="0.08 0.06 0.06" rgba="0.1 0.1 0.1 1"/>
        <!-- Optical axis +x, image up +z, image right -y. -->
        <camera name="head_cam" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="45" resolution="640 480"/>
      </body>
    </body>

    <body name="target" mocap="true" pos="10 0 1">
      <geom name="target_ball" type="sphere" size="0.15" rgba="1 0 0 1"/>
      <site name="target_centre" size="0.01"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="pan_torque" joint="pan" gear="1" ctrlrange="-20 20"/>
    <motor name="tilt_torque" joint="tilt" gear="1" ctrlrange="-20 20"/>
  </actuator>

  <sensor>
    <jointpos name="pan_angle" joint="pan"/>
    <jointpos name="tilt_angle" joint="tilt"/>
    <jointvel name="pan_velocity" joint="pan"/>
    <jointvel name="tilt_velocity" joint="tilt"/>
    <camprojection name="target_pixel" site="target_centre" camera="head_cam"/>
  </sensor>
</mujoco>
