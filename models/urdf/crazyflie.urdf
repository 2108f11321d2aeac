<?xml version="1.0"?>
<!-- Bitcraze Crazyflie 2.x nano quadrotor. Every number is sourced in docs/airframes.md; the inertia is derived
     from the <inertia_geometry> stated below (central box + point-mass motors at the rotors). -->
<robot name="crazyflie">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="1.450850e-05" ixy="0" ixz="0" iyy="1.450850e-05" iyz="0" izz="2.845450e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.035 0.035 0.015"/></geometry>
      <material name="crazyflie_body"><color rgba="0.8 0.8 0.85 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0162635 -0.0162635 0" rpy="0 0 -0.785398"/>
      <geometry><box size="0.046 0.00375 0.00375"/></geometry>
      <material name="crazyflie_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0325269 -0.0325269 0.00375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.00075"/></geometry>
      <material name="crazyflie_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0162635 0.0162635 0" rpy="0 0 2.35619"/>
      <geometry><box size="0.046 0.00375 0.00375"/></geometry>
      <material name="crazyflie_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0325269 0.0325269 0.00375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.00075"/></geometry>
      <material name="crazyflie_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="0.0162635 0.0162635 0" rpy="0 0 0.785398"/>
      <geometry><box size="0.046 0.00375 0.00375"/></geometry>
      <material name="crazyflie_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0325269 0.0325269 0.00375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.00075"/></geometry>
      <material name="crazyflie_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0162635 -0.0162635 0" rpy="0 0 -2.35619"/>
      <geometry><box size="0.046 0.00375 0.00375"/></geometry>
      <material name="crazyflie_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0325269 -0.0325269 0.00375" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0231" length="0.00075"/></geometry>
      <material name="crazyflie_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0691" length="0.015"/></geometry>
    </collision>
  </link>
  <chaoswarm_airframe>
    <param name="kf_n_per_radps2" value="2.8816e-08" source="Foerster 2015: 3.16e-10 N/rpm^2 x (60 / 2 pi)^2"/>
    <param name="km_nm_per_radps2" value="1.7187e-10" source="Foerster 2015: torque/thrust 0.005964552 m x kf (crazyflie-firmware thrustToTorque)"/>
    <param name="motor_tau_s" value="0.03" source="estimate for a 7x16 mm coreless brushed motor"/>
    <param name="max_rotor_speed_radps" value="2272.63" source="21702 rpm max (Foerster 2015 / gym-pybullet-drones cf2x), thrust-to-weight 2.25"/>
    <param name="min_rotor_speed_radps" value="454.5" source="estimate: idle = 0.2 x max rotor speed (4 % of max thrust)"/>
    <param name="drag_coeff_xy_n_per_mps2" value="0.002071" source="derived: quadratic drag equal to the Foerster 2015 rotor drag (10.2506e-7 sum(w) v) at 3 m/s"/>
    <param name="drag_coeff_z_n_per_mps2" value="0.001526" source="derived: cxy x 7.553 / 10.2506, the z/xy ratio of the Foerster 2015 drag matrix"/>
    <param name="powertrain_efficiency" value="0.3" source="estimate: electric 8 W at hover (7 min on 0.925 Wh, Bitcraze spec); coreless motors"/>
    <param name="max_speed_mps" value="3" source="estimate: indoor research envelope"/>
    <param name="max_tilt_deg" value="30" source="estimate"/>
    <param name="battery_wh" value="0.925" source="Bitcraze spec: 250 mAh 3.7 V LiPo"/>
    <param name="rotor_radius_m" value="0.0231" source="Bitcraze 46 mm propellers (gym-pybullet-drones cf2x prop radius 2.31348e-2 m)"/>
    <param name="blade_solidity" value="0.12" source="estimate: 2 blades, mean chord 4.4 mm"/>
    <param name="profile_drag_coeff" value="0.2315" source="derived: Zeng P0 + Pi at hover equals the shaft power n km w_h^3 (docs/airframes.md)"/>
    <param name="induced_power_factor" value="0.1" source="Zeng, Xu and Zhang 2019, Table I (k = 0.1)"/>
    <param name="fuselage_drag_ratio" value="4.202" source="derived: d0 = 2 drag_coeff_xy / (rho s A), same parasite drag as the body drag"/>
    <param name="rotor_drag_coeff_kg_per_rad" value="3.29e-07" source="derived: blade-element H-force k_h = (s delta / 4) rho pi R^3 (Leishman, PHA ch. 5); RotorPy 3.0.0 crazyflie_params k_d = 1.025e-06 kg/rad (Forster 2015 identification, includes blade flapping) is 3x larger, see docs/airframes.md"/>
    <rotor index="0" x_m="0.0325269" y_m="-0.0325269" z_m="0" spin="1"/>
    <rotor index="1" x_m="-0.0325269" y_m="0.0325269" z_m="0" spin="1"/>
    <rotor index="2" x_m="0.0325269" y_m="0.0325269" z_m="0" spin="-1"/>
    <rotor index="3" x_m="-0.0325269" y_m="-0.0325269" z_m="0" spin="-1"/>
    <inertia_geometry body_mass_kg="0.015" body_x_m="0.035" body_y_m="0.035" body_z_m="0.015" motor_mass_kg="0.003" source="estimate: 4 x 3 g motor+prop; rest a 35 x 35 x 15 mm box; compare Foerster 2015 J"/>
  </chaoswarm_airframe>
</robot>
