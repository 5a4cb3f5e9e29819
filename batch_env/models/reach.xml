<!-- A Panda-Reach-like arm: seven hinges with the Franka Emika Panda's published kinematic
     parameters (modified Denavit-Hartenberg, Craig's convention) and joint ranges, built from
     capsules and spheres. Body i sits at (a, -d sin(alpha), d cos(alpha)) in its parent with
     the parent's frame turned by alpha about x; its hinge turns about its own z.

       joint  a (m)     d (m)   alpha
       1      0         0.333   0
       2      0         0       -pi/2
       3      0         0.316   pi/2
       4      0.0825    0       pi/2
       5      -0.0825   0.384   -pi/2
       6      0         0       pi/2
       7      0.088     0       pi/2
       flange 0         0.107   0        (+ 0.1034 m of blocked gripper to the "ee" site)

     The base stands 0.6 m behind the workspace centre (the world origin, on the table top),
     as in panda-gym. Gravity is off: a real Panda compensates it in its controller, and the
     task is reaching, not holding. Nothing collides. Joint position servos track the targets
     that batch_env/reach.cpp computes by damped least-squares inverse kinematics. -->
<mujoco model="reach">
  <compiler angle="radian" coordinate="local" inertiafromgeom="true"/>
  <option timestep="0.002" gravity="0 0 0"/>
  <size njmax="20" nconmax="5" nstack="20000"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true" armature="0.1" damping="100"/>
    <geom contype="0" conaffinity="0" density="1000" rgba="0.9 0.9 0.9 1"/>
    <position kp="5000" ctrllimited="false"/>
  </default>

  <worldbody>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.4 0.4 0.02" rgba="0.5 0.5 0.5 1"/>
    <body name="link0" pos="-0.6 0 0">
      <geom type="capsule" fromto="0 0 0 0 0 0.283" size="0.06"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom type="sphere" size="0.06"/>
        <body name="link2" pos="0 0 0" quat="0.70710678 -0.70710678 0 0">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom type="capsule" fromto="0 0 0 0 -0.256 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom type="capsule" fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom type="capsule" fromto="0 0 0 -0.0825 0.324 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom type="sphere" size="0.055"/>
                <body name="link6" pos="0 0 0" quat="0.70710678 0.70710678 0 0">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom type="capsule" fromto="0 0 0 0.088 0 0" size="0.05"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom type="capsule" fromto="0 0 0 0 0 0.16" size="0.04"/>
                    <site name="ee" pos="0 0 0.2104" size="0.01" rgba="1 0 0 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1"/>
    <position name="joint2" joint="joint2"/>
    <position name="joint3" joint="joint3"/>
    <position name="joint4" joint="joint4"/>
    <position name="joint5" joint="joint5"/>
    <position name="joint6" joint="joint6"/>
    <position name="joint7" joint="joint7"/>
  </actuator>
</mujoco>
