<!--
  PUMA 560, six revolute joints, as an MJCF model.

  Source of every number: ../shared/reference/puma560_toolbox.json, which is
  roboticstoolbox-python 1.5.0 `models.DH.Puma560` (standard DH, the
  Armstrong/Corke consensus parameters).  Units: m, rad, kg, kg*m^2, N*m.

  Kinematics.  Standard DH: T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).  The body
  "link{i}" carries the frame DH{i-1} and rotates with joint i about its local
  z axis.  Its child "link{i+1}" sits at pos = (a_i, 0, d_i), quat = Rx(alpha_i).
  The DH offsets are all zero, so q = 0 is the toolbox's `qz` pose.
  Link i's inertial is given in DH frame i: pos = (a_i, 0, d_i) + Rx(alpha_i) r_i,
  quat = Rx(alpha_i), diaginertia = I_i about the COM.

  Joints.  armature = G^2 * Jm (motor inertia reflected to the joint side).
  No damping or frictionloss: friction is a switchable plant effect in envs/.
  Joint ranges are the toolbox qlim.  One torque motor per joint, gear 1, in N*m;
  the env clips actions, so the motors are not ctrllimited here.

  Values changed for MuJoCo (the joint-space dynamics M(q), C(q,qd)qd, g(q) stay
  exactly those of the toolbox; tests/envs/test_dynamics.py checks to 1e-6):
  * link1: the toolbox mass is 0 and I = diag(0, 0.35, 0) in DH frame 1.  MuJoCo
    needs a positive mass and an inertia satisfying the triangle inequality.  Link 1
    only ever rotates about joint 1's axis (the base is fixed), so only its inertia
    about that axis (0.35) enters the dynamics.  We give it mass 1e-3 kg with the
    COM on joint 1's axis (no gravity torque, no M(q) contribution: the distance to
    the only axis it turns about is zero) and inertia 0.2 about the two other axes.
  * link3: I = diag(0.066, 0.086, 0.0125) breaks MuJoCo's triangle inequality
    (0.066 + 0.0125 < 0.086).  We move an inertia A(1 - z z^T), A = 0.01 kg*m^2,
    about joint 3's axis z from link 2 to link 3.  Such a tensor is invariant under
    rotation about z and annihilates z, so with omega3 = omega2 + qd3 z its kinetic
    energy 1/2 omega^T J omega is the same on either link: the dynamics are unchanged.
    Joint 3's axis is z of DH frame 2 (link 2: Ixx, Iyy lose A) and -y of DH frame 3
    (link 3: Ixx, Izz gain A).  Toolbox's balanceinertia is NOT used: it changes M(q).
-->
<mujoco model="puma560">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <!-- The arm has no contact model in the paper; links may pass the floor. -->
    <flag contact="disable"/>
  </option>

  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <quality shadowsize="1024"/>
    <global offwidth="1920" offheight="1080"/>
  </visual>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true"/>
    <motor gear="1" ctrllimited="false"/>
    <geom contype="0" conaffinity="0" group="1"/>
    <default class="shell">
      <geom material="cream"/>
    </default>
    <default class="hub">
      <geom type="cylinder" material="charcoal"/>
    </default>
  </default>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.75" rgb2="0.1 0.12 0.15" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.26 0.28 0.30" width="512" height="512" mark="edge" markrgb="0.4 0.42 0.44"/>
    <material name="floor" texture="grid" texrepeat="6 6" reflectance="0.1"/>
    <material name="cream" rgba="0.86 0.83 0.74 1" specular="0.4" shininess="0.4"/>
    <material name="charcoal" rgba="0.18 0.18 0.20 1" specular="0.3"/>
    <material name="steel" rgba="0.55 0.57 0.60 1" specular="0.6" shininess="0.6"/>
    <material name="target" rgba="0.1 0.8 0.3 0.35"/>
  </asset>

  <worldbody>
    <light name="key" pos="1.5 -1.5 3" dir="-0.5 0.5 -1" diffuse="0.8 0.8 0.8" castshadow="true"/>
    <light name="fill" pos="-1.5 1 2.5" dir="0.5 -0.3 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="floor" group="0"/>
    <camera name="front" pos="2.1 -1.6 1.45" xyaxes="0.606 0.795 0 -0.28 0.214 0.936" fovy="50"/>
    <camera name="side" pos="0 -2.6 1.0" xyaxes="1 0 0 0 0.1 0.995" fovy="50"/>

    <!-- Pedestal: the fixed column from the floor to the shoulder (DH d1). -->
    <geom name="pedestal" type="cylinder" fromto="0 0 0 0 0 0.56" size="0.11" class="shell"/>
    <geom name="pedestal_foot" type="cylinder" fromto="0 0 0 0 0 0.04" size="0.2" material="charcoal"/>

    <body name="link1" pos="0 0 0">
      <!-- Link 1 (waist): frame DH0, rotates about the vertical base axis. -->
      <joint name="joint1" range="-2.792526803190927 2.792526803190927" armature="0.784029968642"/>
      <!-- MuJoCo adjustment: mass 0 -> 1e-3 on the joint axis; inertia 0.2 about the
           two axes normal to joint 1 (never excited); 0.35 about joint 1 as in the toolbox. -->
      <inertial pos="0 0 0.67183" mass="0.001" diaginertia="0.2 0.2 0.35"/>
      <geom name="waist" type="cylinder" fromto="0 0 0.56 0 0 0.74" size="0.1" class="shell"/>

      <body name="link2" pos="0 0 0.67183" quat="0.7071067811865476 0.7071067811865476 0 0">
        <!-- Link 2 (upper arm): frame DH1 = Tz(d1) Rx(pi/2). -->
        <joint name="joint2" range="-0.7853981633974483 3.9269908169872414" armature="2.324814845"/>
        <!-- r2 = (-0.3638, 0.006, 0.2275) in DH2; MuJoCo adjustment: Ixx, Iyy 0.13, 0.524
             -> 0.12, 0.514 (A = 0.01 moved to link 3, see the header). -->
        <inertial pos="0.068 0.006 0.2275" quat="1 0 0 0" mass="17.4" diaginertia="0.12 0.514 0.539"/>
        <geom name="shoulder_hub" fromto="0 0 -0.12 0 0 0.26" size="0.095" class="hub"/>
        <geom name="upper_arm" type="capsule" fromto="0 0 0.2 0.4318 0 0.2" size="0.075" class="shell"/>
        <geom name="upper_arm_web" type="box" pos="0.2159 0 0.2" size="0.2 0.06 0.04" class="shell"/>

        <body name="link3" pos="0.4318 0 0" quat="1 0 0 0">
          <!-- Link 3 (forearm): frame DH2 = DH1 Tx(a2). -->
          <joint name="joint3" range="-3.9269908169872414 0.7853981633974483" armature="0.576873331938"/>
          <!-- r3 = (-0.0203, -0.0141, 0.07) in DH3; MuJoCo adjustment: Ixx, Izz 0.066, 0.0125
               -> 0.076, 0.0225 (A = 0.01 from link 2, see the header). -->
          <inertial pos="0 0.07 0.16415" quat="0.7071067811865476 -0.7071067811865476 0 0" mass="4.8" diaginertia="0.076 0.086 0.0225"/>
          <geom name="elbow_hub" fromto="0 0 0.08 0 0 0.25" size="0.075" class="hub"/>

          <body name="link4" pos="0.0203 0 0.15005" quat="0.7071067811865476 -0.7071067811865476 0 0">
            <!-- Link 4 (wrist roll): frame DH3 = DH2 Tz(d3) Tx(a3) Rx(-pi/2). -->
            <joint name="joint4" range="-1.9198621771937625 2.9670597283903604" armature="0.19079062612368"/>
            <inertial pos="0 0 0.4508" quat="0.7071067811865476 0.7071067811865476 0 0" mass="0.82" diaginertia="0.0018 0.0013 0.0018"/>
            <geom name="forearm" type="capsule" fromto="0 0 -0.05 0 0 0.38" size="0.055" class="shell"/>

            <body name="link5" pos="0 0 0.4318" quat="0.7071067811865476 0.7071067811865476 0 0">
              <!-- Link 5 (wrist pitch): frame DH4 = DH3 Tz(d4) Rx(pi/2). -->
              <joint name="joint5" range="-1.7453292519943295 1.7453292519943295" armature="0.17070629165700002"/>
              <inertial pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0" mass="0.34" diaginertia="0.0003 0.0004 0.0003"/>
              <geom name="wrist" fromto="0 0 -0.045 0 0 0.045" size="0.045" class="hub"/>

              <body name="link6" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <!-- Link 6 (flange): frame DH5 = DH4 Rx(-pi/2). -->
                <joint name="joint6" range="-4.642575810304916 4.642575810304916" armature="0.19406450566800004"/>
                <inertial pos="0 0 0.032" quat="1 0 0 0" mass="0.09" diaginertia="0.00015 0.00015 4e-05"/>
                <geom name="flange" type="cylinder" fromto="0 0 0.0 0 0 0.06" size="0.03" material="steel"/>
                <site name="end_effector" pos="0 0 0.06" size="0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1"/>
    <motor name="motor2" joint="joint2"/>
    <motor name="motor3" joint="joint3"/>
    <motor name="motor4" joint="joint4"/>
    <motor name="motor5" joint="joint5"/>
    <motor name="motor6" joint="joint6"/>
  </actuator>
</mujoco>
