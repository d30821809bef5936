<!--
Ackermann-steered, rear-wheel-drive car for the ecpid testbed.

Frames: REP 103, chassis +x forward, +y left, +z up. The chassis frame origin is the
rear-axle centre at wheel-centre height (the kinematic bicycle's reference point).

The numbers below are the defaults written out by ecpid.plants.registry (build_model recomputes
every derived value from the named parameters; a test checks this file equals the
defaults). Design, sources and reasoning: docs/design.md, section ecpid.plants.ackermann.

  mass 2140 kg total (paper), wheelbase 2.5 m (paper), track 1.6 m, wheel radius 0.33 m
  wheels 20 kg, spin inertia 0.45*m*r^2 = 0.980 kg m^2; front knuckles 15 kg
  centre of mass at mid-wheelbase, 0.55 m above ground
  whole-car inertia about the COM: roll 770, pitch 3177, yaw 3344 kg m^2
  steering servo: kp 20000 N m/rad, I_steer 47.83 kg m^2 (armature 46.52), natural
    frequency 20.4 rad/s, critically damped (kv = 2*sqrt(kp*I_steer) = 1956 N m s/rad)
  drag b = 0.33 N s^2/m^2 (paper): F = -b |a| a on the airspeed a (the velocity of the
    site drag_point at the centre of mass, less the wind), computed by the plant before
    every physics step and applied there through the actuators drag_x/y/z (world axes);
    no MuJoCo fluid model (medium density 0)
  steering: virtual hinge steer_bicycle (phi) + position servo "steer"; knuckles follow
    phi through quartic joint equalities fitted to exact Ackermann angles
  drive: tendon rear_differential, coef r/2 on each rear wheel = open differential;
    actuator "drive" control = total traction force at the rear contact patches (N)
  tyres (tyre_model magic_formula, the default written here): frictionless sphere contacts
    (condim 1) in explicit pairs with the road carry the normal load; the Magic Formula
    force (ecpid.plants.tyres) enters every physics step through the tyre_* actuators at
    the patch_* sites; suspension: vertical sliders suspension_*, spring in series with
    the tyre rate (40.0 / 40.6 kN/m front / rear), damping 2542 / 2961 N s/m, preloaded to
    the static corner loads, travel +-0.15 m. tyre_model contact removes the sliders,
    sites, tyre actuators and sensors and gives the pairs condim 3, Coulomb friction 1.0,
    no rolling friction (the rigid car)
  governor: passive brakes on the differential past 250 km/h wheel speed
  timestep 0.002 s, implicitfast, Newton, elliptic friction cones
-->
<mujoco model="ackermann_car">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" solver="Newton" cone="elliptic"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <joint damping="0" frictionloss="0" armature="0"/>
    <!-- Shapes only; mass comes from each body's inertial. -->
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
    <!-- Tyre shape: one contact point under the wheel centre. Its contact with the road
         is the explicit pair below, so the tyre takes no part in bitmask collisions. -->
    <default class="tyre">
      <geom type="sphere" contype="0" conaffinity="0" group="3" mass="0"
            rgba="0.1 0.1 0.1 0.3"/>
    </default>
    <!-- Suspension (tyre_model magic_formula): a sprung, damped vertical slider per
         wheel; rates, preload and travel are written by ecpid.plants.ackermann. -->
    <default class="suspension">
      <joint type="slide" axis="0 0 1" range="-0.15 0.15"/>
    </default>
    <!-- Contact-patch point under the wheel centre, on a body that steers but does not
         spin: the tyre forces act there (actuators tyre_*) and its velocity is the slip. -->
    <default class="patch">
      <site type="sphere" size="0.03" pos="0 0 -0.33" group="4" rgba="1 0.5 0 1"/>
    </default>
    <!-- Touch-sensor volume around the wheel: the tyre-road normal force. -->
    <default class="load">
      <site type="sphere" size="0.396" group="5" rgba="0 0 0 0"/>
    </default>
    <default class="rim">
      <geom type="cylinder" zaxis="0 1 0" contype="0" conaffinity="0" group="1" mass="0"
            rgba="0.15 0.15 0.15 1"/>
    </default>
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
    <!-- Reference frame of the tyre and drag force actuators: forces are given in world axes. -->
    <site name="road_frame" size="0.01" group="5" rgba="0 0 0 0"/>
    <light name="sun" directional="true" pos="0 0 50" dir="0.3 0.2 -1"/>
    <!-- Collision bits: road contype 1 / conaffinity 2, car geoms contype 2 /
         conaffinity 1, so the car touches the road and never itself. -->
    <geom name="ground" type="plane" size="0 0 1" contype="1" conaffinity="2"
          friction="1 0 0" material="grid"/>

    <body name="chassis" pos="0 0 0.33">
      <freejoint name="chassis_free"/>
      <inertial pos="1.2315265 0 0.2319213" mass="2029.999" diaginertia="691.96059 2994.2602 3098.3538"/>
      <site name="rear_axle" size="0.05" rgba="1 1 0 1"/>
      <!-- Lower body: collides with the road only if the car rolls over. -->
      <geom name="body_shell" type="box" pos="1.225 0 0.12" size="2.225 0.68 0.3"
            contype="2" conaffinity="1" mass="0" rgba="0.7 0.1 0.1 1"/>
      <geom name="cabin" class="visual" type="box" pos="1.125 0 0.64" size="1.335 0.63 0.22"
            rgba="0.2 0.25 0.35 1"/>
      <!-- Where the aerodynamic drag acts (the centre of mass): its velocity is the
           drag law's input, actuators drag_x/y/z its output. -->
      <site name="drag_point" pos="1.25 0 0.22" size="0.2" group="5" rgba="0 0.6 1 0.3"/>
      <camera name="chase" pos="-7 0 2.5" xyaxes="0 -1 0 0.3 0 1" mode="track"/>

      <!-- Virtual steering body at the front-axle centre: its hinge is phi. -->
      <body name="steer_body" pos="2.5 0 0">
        <joint name="steer_bicycle" type="hinge" axis="0 0 1" armature="46.52"/>
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-6 1e-6 1e-6"/>
      </body>

      <!-- Kingpins are vertical through the wheel centres: zero scrub, zero trail. -->
      <body name="knuckle_left" pos="2.5 0.8 0">
        <joint name="suspension_fl" class="suspension" stiffness="39980.332" damping="2541.6294" springref="-0.1226852"/>
        <joint name="steer_left" type="hinge" axis="0 0 1"/>
        <site name="patch_fl" class="patch"/>
        <inertial pos="0 0 0" mass="15" diaginertia="0.1 0.1 0.1"/>
        <body name="wheel_front_left">
          <joint name="wheel_fl" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="20" diaginertia="0.5567167 0.9801 0.5567167"/>
          <geom name="tyre_front_left" class="tyre" size="0.33"/>
          <site name="load_fl" class="load"/>
          <geom name="rim_front_left" class="rim" size="0.33 0.1"/>
        </body>
      </body>
      <body name="knuckle_right" pos="2.5 -0.8 0">
        <joint name="suspension_fr" class="suspension" stiffness="39980.332" damping="2541.6294" springref="-0.1226852"/>
        <joint name="steer_right" type="hinge" axis="0 0 1"/>
        <site name="patch_fr" class="patch"/>
        <inertial pos="0 0 0" mass="15" diaginertia="0.1 0.1 0.1"/>
        <body name="wheel_front_right">
          <joint name="wheel_fr" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="20" diaginertia="0.5567167 0.9801 0.5567167"/>
          <geom name="tyre_front_right" class="tyre" size="0.33"/>
          <site name="load_fr" class="load"/>
          <geom name="rim_front_right" class="rim" size="0.33 0.1"/>
        </body>
      </body>
      <!-- The rear wheels spin on their own body, so their patch sites sit on the chassis:
           the slider is rigid but along z, so the wheel's contact point moves with them
           but for the suspension travel. -->
      <site name="patch_rl" class="patch" pos="0 0.8 -0.33"/>
      <body name="wheel_rear_left" pos="0 0.8 0">
        <joint name="suspension_rl" class="suspension" stiffness="40585.927" damping="2960.7602" springref="-0.12448034"/>
        <joint name="wheel_rl" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="20" diaginertia="0.5567167 0.9801 0.5567167"/>
        <geom name="tyre_rear_left" class="tyre" size="0.33"/>
        <site name="load_rl" class="load"/>
        <geom name="rim_rear_left" class="rim" size="0.33 0.1"/>
      </body>
      <site name="patch_rr" class="patch" pos="0 -0.8 -0.33"/>
      <body name="wheel_rear_right" pos="0 -0.8 0">
        <joint name="suspension_rr" class="suspension" stiffness="40585.927" damping="2960.7602" springref="-0.12448034"/>
        <joint name="wheel_rr" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="20" diaginertia="0.5567167 0.9801 0.5567167"/>
        <geom name="tyre_rear_right" class="tyre" size="0.33"/>
        <site name="load_rr" class="load"/>
        <geom name="rim_rear_right" class="rim" size="0.33 0.1"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- Tyre-road contacts. magic_formula (as written): condim 1, the normal force only.
         contact (tyre_model contact) gives them condim 3:
         Coulomb friction (tire_friction) in both tangent directions,
         none rolling or torsional. solreffriction 0.1 s: MuJoCo's soft friction pushes
         sliding bodies apart in proportion to the friction rows' damping times the slip
         speed; with the default (solref 0.02 s) a car sliding sideways at 10-40 m/s hops
         off the road. Five times softer friction damping keeps that under a few mm, at the
         price of more creep (cornering drag 40 N at 1.1 m/s^2 lateral, slow circle). -->
    <pair name="road_front_left" geom1="ground" geom2="tyre_front_left" condim="1"
          friction="1 1 0 0 0" solreffriction="0.1 1"/>
    <pair name="road_front_right" geom1="ground" geom2="tyre_front_right" condim="1"
          friction="1 1 0 0 0" solreffriction="0.1 1"/>
    <pair name="road_rear_left" geom1="ground" geom2="tyre_rear_left" condim="1"
          friction="1 1 0 0 0" solreffriction="0.1 1"/>
    <pair name="road_rear_right" geom1="ground" geom2="tyre_rear_right" condim="1"
          friction="1 1 0 0 0" solreffriction="0.1 1"/>
  </contact>

  <equality>
    <!-- knuckle = poly(phi); solref timeconst = 2*timestep, the stiffest resolvable. -->
    <joint name="ackermann_left" joint1="steer_left" joint2="steer_bicycle" solref="0.004 1"
           polycoef="0 1.0034556 0.32172793 0.06327725 -0.09139762"/>
    <joint name="ackermann_right" joint1="steer_right" joint2="steer_bicycle" solref="0.004 1"
           polycoef="0 1.0034556 -0.32172793 0.06327725 0.09139762"/>
  </equality>

  <tendon>
    <!-- Length = mean rear contact-patch travel; force F gives F*r/2 on each wheel. -->
    <fixed name="rear_differential">
      <joint joint="wheel_rl" coef="0.165"/>
      <joint joint="wheel_rr" coef="0.165"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- control = phi (rad); critically damped: kv = 2*sqrt(kp*I_steer). -->
    <position name="steer" joint="steer_bicycle" kp="20000" kv="1956.1888" ctrlrange="-0.523599 0.523599"/>
    <!-- control = total traction force at the rear contact patches (N). -->
    <motor name="drive" tendon="rear_differential" gear="1" ctrlrange="-22000 22000"/>
    <!-- Governor (engine rev limit): passive one-sided dampers on the mean rear-wheel
         surface speed beyond +-rev_limit (69.444 m/s = 250 km/h); force =
         clamp(kv*(rev_limit - v), -2*force_limit, 0) and its mirror, kv = 20000 N s/m.
         Without it a drive force above the tyres' grip spins the wheels up without bound. -->
    <general name="governor_forward" tendon="rear_differential" gainprm="0" biastype="affine"
             biasprm="1388888.9 0 -20000" forcelimited="true" forcerange="-44000 0"
             ctrllimited="false"/>
    <general name="governor_reverse" tendon="rear_differential" gainprm="0" biastype="affine"
             biasprm="-1388888.9 0 -20000" forcelimited="true" forcerange="0 44000"
             ctrllimited="false"/>
    <!-- Tyre forces (tyre_model magic_formula), written every physics step by the plant:
         world-frame x and y force at the patch and the spin torque of that force on the
         wheel, with its slip damping (biasprm[2]) integrated implicitly. -->
    <motor name="tyre_x_fl" site="patch_fl" refsite="road_frame" gear="1 0 0 0 0 0"/>
    <motor name="tyre_y_fl" site="patch_fl" refsite="road_frame" gear="0 1 0 0 0 0"/>
    <general name="tyre_spin_fl" joint="wheel_fl" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <motor name="tyre_x_fr" site="patch_fr" refsite="road_frame" gear="1 0 0 0 0 0"/>
    <motor name="tyre_y_fr" site="patch_fr" refsite="road_frame" gear="0 1 0 0 0 0"/>
    <general name="tyre_spin_fr" joint="wheel_fr" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <motor name="tyre_x_rl" site="patch_rl" refsite="road_frame" gear="1 0 0 0 0 0"/>
    <motor name="tyre_y_rl" site="patch_rl" refsite="road_frame" gear="0 1 0 0 0 0"/>
    <general name="tyre_spin_rl" joint="wheel_rl" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <motor name="tyre_x_rr" site="patch_rr" refsite="road_frame" gear="1 0 0 0 0 0"/>
    <motor name="tyre_y_rr" site="patch_rr" refsite="road_frame" gear="0 1 0 0 0 0"/>
    <general name="tyre_spin_rr" joint="wheel_rr" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <!-- Aerodynamic drag, written every physics step by the plant: world-frame force at
         the centre of mass. -->
    <motor name="drag_x" site="drag_point" refsite="road_frame" gear="1 0 0 0 0 0"/>
    <motor name="drag_y" site="drag_point" refsite="road_frame" gear="0 1 0 0 0 0"/>
    <motor name="drag_z" site="drag_point" refsite="road_frame" gear="0 0 1 0 0 0"/>
  </actuator>

  <sensor>
    <velocimeter name="chassis_velocity" site="rear_axle"/>
    <frameangvel name="chassis_angvel" objtype="site" objname="rear_axle"/>
    <framepos name="chassis_pos" objtype="site" objname="rear_axle"/>
    <framequat name="chassis_quat" objtype="site" objname="rear_axle"/>
    <jointpos name="steer_angle" joint="steer_bicycle"/>
    <!-- Tyre inputs, one block of 11 per wheel (fl, fr, rl, rr): patch x and y axes and
         velocity (world), wheel spin rate, normal force (one physics step old). -->
    <framexaxis name="patch_x_fl" objtype="site" objname="patch_fl"/>
    <frameyaxis name="patch_y_fl" objtype="site" objname="patch_fl"/>
    <framelinvel name="patch_velocity_fl" objtype="site" objname="patch_fl"/>
    <jointvel name="spin_fl" joint="wheel_fl"/>
    <touch name="load_fl" site="load_fl"/>
    <framexaxis name="patch_x_fr" objtype="site" objname="patch_fr"/>
    <frameyaxis name="patch_y_fr" objtype="site" objname="patch_fr"/>
    <framelinvel name="patch_velocity_fr" objtype="site" objname="patch_fr"/>
    <jointvel name="spin_fr" joint="wheel_fr"/>
    <touch name="load_fr" site="load_fr"/>
    <framexaxis name="patch_x_rl" objtype="site" objname="patch_rl"/>
    <frameyaxis name="patch_y_rl" objtype="site" objname="patch_rl"/>
    <framelinvel name="patch_velocity_rl" objtype="site" objname="patch_rl"/>
    <jointvel name="spin_rl" joint="wheel_rl"/>
    <touch name="load_rl" site="load_rl"/>
    <framexaxis name="patch_x_rr" objtype="site" objname="patch_rr"/>
    <frameyaxis name="patch_y_rr" objtype="site" objname="patch_rr"/>
    <framelinvel name="patch_velocity_rr" objtype="site" objname="patch_rr"/>
    <jointvel name="spin_rr" joint="wheel_rr"/>
    <touch name="load_rr" site="load_rr"/>
    <!-- The drag law's input: the velocity of drag_point (world). -->
    <framelinvel name="drag_velocity" objtype="site" objname="drag_point"/>
  </sensor>
</mujoco>
