<!--
  Unitree Go2 quadruped for corridorpush (MJCF, SI units: m, kg, kg m^2, rad, N m, rad/s).
  Written by hand from ../shared/reference/go2_facts.json; no other project's model file was copied.
  Frames: x forward, y left, z up. Tree order FL, FR, RL, RR (hip, thigh, calf each); this is the order
  of qpos / joint_q. The Unitree SDK (and menagerie's actuator list) uses FR, FL, RR, RL instead: see
  SDK_TO_MODEL / MODEL_TO_SDK in robots/__init__.py.

  Which source each block follows, and why:
  * Kinematics (body positions, joint axes, joint ranges): unitree_ros go2_description URDF, which
    menagerie go2.xml and unitree_mujoco go2.xml reproduce exactly (facts "joints").
  * Inertials (mass, CoM, principal moments diaginertia + principal-axes quat wxyz): menagerie go2.xml
    (= unitree_mujoco go2.xml). Those files were made for MuJoCo, which is our solver (Newton
    SolverMuJoCo). Trunk, hip and thigh agree with the URDF (diaginertia are the eigenvalues of the URDF
    tensors); the calf is menagerie's 0.241352 kg body with the foot mass folded in, as menagerie does
    (the URDF has a 0.154 kg calf plus a separate 0.04 kg foot link). The URDF's 12 rotor links
    (0.089 kg each, added 2024) and the 2 x 0.001 kg head links are not modelled. Total mass
    6.921 + 4 x (0.678 + 1.152 + 0.241352) = 15.206408 kg.
  * Effort limits 23.7 / 23.7 / 45.43 N m (hip / thigh / calf) and velocity limits 30.1 / 30.1 / 15.7
    rad/s: the current unitree_ros URDF (knee changed 2023-10-11), equal to menagerie's motor ctrlrange.
    The 35.55 N m / 20.07 rad/s knee of unitree_rl_gym and NP3O is a copy of the original 2023-09-05
    URDF, which Unitree has since corrected. Effort limits sit in each joint's actuatorfrcrange, which
    Newton's MJCF importer reads into model.joint_effort_limit (MuJoCo itself applies actuatorfrcrange
    only to actuator forces; there are no actuators here, so the simulator clips its PD torque).
    Newton's MJCF importer does not read velocity limits at all (model.joint_velocity_limit keeps the
    builder default), so both limits are also stored below as <custom><numeric> entries
    "{joint}_effort_limit" and "{joint}_velocity_limit"; robots/__init__.py reads them from here and
    checks that each effort entry equals the joint's actuatorfrcrange.
  * Joint dynamics: armature 0.01 kg m^2 (rotor inertia reflected through the gearbox; menagerie and
    unitree_mujoco agree), damping 0.1 N m s/rad (unitree_mujoco; menagerie's 2.0 would add a large
    viscous term on top of our explicit PD damping kd = 1.0), frictionloss 0: the RL configs this
    project follows (legged_gym / NP3O) model no joint dry friction, and friction loss adds a
    constraint row per dof to every MuJoCo step.
  * No actuators: the simulator applies explicit PD torques through Newton's control.joint_f.
  * Collision primitives: unitree_ros URDF = menagerie go2.xml (trunk box, head cylinder + sphere, hip
    cylinders, the full 0.213 m thigh box of unitree_ros / menagerie rather than rl_gym's shortened 0.11 m
    one, foot spheres r = 0.022 at (-0.002, 0, -0.213) in the calf). The two calf cylinders are modelled
    as CAPSULES (cheaper and more robust in MuJoCo and Newton collision) with the cylinders' radius and
    tip-to-tip length: capsule half-length = cylinder half-length - radius. The FL upper calf is the
    asymmetric r = 0.012, x = 0.008, pitch -0.21 of every source; FR/RL/RR use r = 0.013, x = 0.01,
    pitch -0.2. The URDF-only "calflower1" cylinder is left out, as menagerie does.
  * Friction: feet 0.8, every other geom 0.6 (menagerie); contact dimension 3 (plain Coulomb
    point contacts, as in legged_gym / Isaac Gym); the simulator randomises friction anyway.
  * No self-collision: robot geoms have contype 2, conaffinity 1. MuJoCo's rule (contype_a &
    conaffinity_b) | (contype_b & conaffinity_a) gives 2&1 | 2&1 = 0 between two robot geoms and
    2&1 | 1&1 = 1 against default geoms (contype 1, conaffinity 1: ground, box, obstacles).
  * Trunk default height 0.445 m as menagerie (the simulator overwrites it); IMU site from the URDF
    imu_joint / menagerie site.
-->
<mujoco model="go2">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="go2">
      <!-- armature [kg m^2], damping [N m s/rad], frictionloss [N m] -->
      <joint armature="0.01" damping="0.1" frictionloss="0"/>
      <default class="collision">
        <geom contype="2" conaffinity="1" condim="3" friction="0.6"/>
        <default class="foot">
          <geom type="sphere" size="0.022" pos="-0.002 0 -0.213" friction="0.8"/>
        </default>
      </default>
    </default>
  </default>

  <custom>
    <!-- effort limit [N m] (= |actuatorfrcrange|) and velocity limit [rad/s] per joint -->
    <numeric name="FL_hip_joint_effort_limit" data="23.7"/>
    <numeric name="FL_thigh_joint_effort_limit" data="23.7"/>
    <numeric name="FL_calf_joint_effort_limit" data="45.43"/>
    <numeric name="FR_hip_joint_effort_limit" data="23.7"/>
    <numeric name="FR_thigh_joint_effort_limit" data="23.7"/>
    <numeric name="FR_calf_joint_effort_limit" data="45.43"/>
    <numeric name="RL_hip_joint_effort_limit" data="23.7"/>
    <numeric name="RL_thigh_joint_effort_limit" data="23.7"/>
    <numeric name="RL_calf_joint_effort_limit" data="45.43"/>
    <numeric name="RR_hip_joint_effort_limit" data="23.7"/>
    <numeric name="RR_thigh_joint_effort_limit" data="23.7"/>
    <numeric name="RR_calf_joint_effort_limit" data="45.43"/>
    <numeric name="FL_hip_joint_velocity_limit" data="30.1"/>
    <numeric name="FL_thigh_joint_velocity_limit" data="30.1"/>
    <numeric name="FL_calf_joint_velocity_limit" data="15.7"/>
    <numeric name="FR_hip_joint_velocity_limit" data="30.1"/>
    <numeric name="FR_thigh_joint_velocity_limit" data="30.1"/>
    <numeric name="FR_calf_joint_velocity_limit" data="15.7"/>
    <numeric name="RL_hip_joint_velocity_limit" data="30.1"/>
    <numeric name="RL_thigh_joint_velocity_limit" data="30.1"/>
    <numeric name="RL_calf_joint_velocity_limit" data="15.7"/>
    <numeric name="RR_hip_joint_velocity_limit" data="30.1"/>
    <numeric name="RR_thigh_joint_velocity_limit" data="30.1"/>
    <numeric name="RR_calf_joint_velocity_limit" data="15.7"/>
  </custom>

  <worldbody>
    <body name="trunk" pos="0 0 0.445" childclass="go2">
      <inertial pos="0.021112 0 -0.005366" mass="6.921"
                quat="-0.000543471 0.713435 -0.00173769 0.700719"
                diaginertia="0.107027 0.0980771 0.0244531"/>
      <freejoint name="floating_base"/>
      <!-- trunk box: full extents 0.3762 x 0.0935 x 0.114 m -->
      <geom name="trunk_collision" class="collision" type="box" size="0.1881 0.04675 0.057"/>
      <!-- head: cylinder r 0.05, length 0.09 along z; sphere r 0.047 -->
      <geom name="head_upper" class="collision" type="cylinder" size="0.05 0.045" pos="0.285 0 0.01"/>
      <geom name="head_lower" class="collision" type="sphere" size="0.047" pos="0.293 0 -0.06"/>
      <site name="imu" pos="-0.02557 0 0.04232"/>

      <!-- ============================== FL ============================== -->
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.0054 0.00194 -0.000105" mass="0.678"
                  quat="0.497014 0.499245 0.505462 0.498237"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FL_hip_joint" type="hinge" axis="1 0 0" range="-1.0472 1.0472"
               actuatorfrcrange="-23.7 23.7"/>
        <!-- hip cylinder r 0.046, length 0.04, axis along y (quat = 90 deg about x) -->
        <geom name="FL_hip_collision" class="collision" type="cylinder" size="0.046 0.02"
              pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152"
                    quat="0.829533 0.0847635 -0.0200632 0.551623"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FL_thigh_joint" type="hinge" axis="0 1 0" range="-1.5708 3.4907"
                 actuatorfrcrange="-23.7 23.7"/>
          <!-- thigh box 0.213 x 0.0245 x 0.034 m, long axis along z (quat = 90 deg about y) -->
          <geom name="FL_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" mass="0.241352"
                      quat="0.710672 0.00154099 -0.00450087 0.703508"
                      diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FL_calf_joint" type="hinge" axis="0 1 0" range="-2.7227 -0.83776"
                   actuatorfrcrange="-45.43 45.43"/>
            <!-- upper calf: r 0.012, half-length 0.06 - 0.012 = 0.048, pitch -0.21 -->
            <geom name="FL_calf_upper" class="collision" type="capsule" size="0.012 0.048"
                  pos="0.008 0 -0.06" quat="0.994493 0 -0.104807 0"/>
            <!-- lower calf: r 0.011, half-length 0.0325 - 0.011 = 0.0215, pitch +0.05 -->
            <geom name="FL_calf_lower" class="collision" type="capsule" size="0.011 0.0215"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="FL_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- ============================== FR ============================== -->
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.0054 -0.00194 -0.000105" mass="0.678"
                  quat="0.498237 0.505462 0.499245 0.497014"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FR_hip_joint" type="hinge" axis="1 0 0" range="-1.0472 1.0472"
               actuatorfrcrange="-23.7 23.7"/>
        <geom name="FR_hip_collision" class="collision" type="cylinder" size="0.046 0.02"
              pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152"
                    quat="0.551623 -0.0200632 0.0847635 0.829533"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FR_thigh_joint" type="hinge" axis="0 1 0" range="-1.5708 3.4907"
                 actuatorfrcrange="-23.7 23.7"/>
          <geom name="FR_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" mass="0.241352"
                      quat="0.703508 -0.00450087 0.00154099 0.710672"
                      diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FR_calf_joint" type="hinge" axis="0 1 0" range="-2.7227 -0.83776"
                   actuatorfrcrange="-45.43 45.43"/>
            <!-- upper calf: r 0.013, half-length 0.06 - 0.013 = 0.047, pitch -0.2 -->
            <geom name="FR_calf_upper" class="collision" type="capsule" size="0.013 0.047"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="FR_calf_lower" class="collision" type="capsule" size="0.011 0.0215"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- ============================== RL ============================== -->
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.0054 0.00194 -0.000105" mass="0.678"
                  quat="0.505462 0.498237 0.497014 0.499245"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RL_hip_joint" type="hinge" axis="1 0 0" range="-1.0472 1.0472"
               actuatorfrcrange="-23.7 23.7"/>
        <geom name="RL_hip_collision" class="collision" type="cylinder" size="0.046 0.02"
              pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152"
                    quat="0.829533 0.0847635 -0.0200632 0.551623"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <!-- rear thigh range is shifted by +1.0472 relative to the front -->
          <joint name="RL_thigh_joint" type="hinge" axis="0 1 0" range="-0.5236 4.5379"
                 actuatorfrcrange="-23.7 23.7"/>
          <geom name="RL_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" mass="0.241352"
                      quat="0.710672 0.00154099 -0.00450087 0.703508"
                      diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RL_calf_joint" type="hinge" axis="0 1 0" range="-2.7227 -0.83776"
                   actuatorfrcrange="-45.43 45.43"/>
            <geom name="RL_calf_upper" class="collision" type="capsule" size="0.013 0.047"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="RL_calf_lower" class="collision" type="capsule" size="0.011 0.0215"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>

      <!-- ============================== RR ============================== -->
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.0054 -0.00194 -0.000105" mass="0.678"
                  quat="0.499245 0.497014 0.498237 0.505462"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RR_hip_joint" type="hinge" axis="1 0 0" range="-1.0472 1.0472"
               actuatorfrcrange="-23.7 23.7"/>
        <geom name="RR_hip_collision" class="collision" type="cylinder" size="0.046 0.02"
              pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152"
                    quat="0.551623 -0.0200632 0.0847635 0.829533"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RR_thigh_joint" type="hinge" axis="0 1 0" range="-0.5236 4.5379"
                 actuatorfrcrange="-23.7 23.7"/>
          <geom name="RR_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" mass="0.241352"
                      quat="0.703508 -0.00450087 0.00154099 0.710672"
                      diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RR_calf_joint" type="hinge" axis="0 1 0" range="-2.7227 -0.83776"
                   actuatorfrcrange="-45.43 45.43"/>
            <geom name="RR_calf_upper" class="collision" type="capsule" size="0.013 0.047"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="RR_calf_lower" class="collision" type="capsule" size="0.011 0.0215"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
