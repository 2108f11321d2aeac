<?xml version="1.0"?>
<!-- DJI Matrice 300 RTK class quadrotor. Every number is sourced in docs/airframes.md; the inertia is derived
     from the <inertia_geometry> stated below (central box + point-mass motors at the rotors). -->
<robot name="matrice300">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="6.3"/>
      <inertia ixx="2.186681e-01" ixy="0" ixz="0" iyy="2.411681e-01" iyz="0" izz="4.298362e-01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.35 0.25 0.2"/></geometry>
      <material name="matrice300_body"><color rgba="0.3 0.3 0.32 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.158215 -0.158215 0" rpy="0 0 -0.785398"/>
      <geometry><box size="0.4475 0.05 0.05"/></geometry>
      <material name="matrice300_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.31643 -0.31643 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2667" length="0.01"/></geometry>
      <material name="matrice300_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.158215 0.158215 0" rpy="0 0 2.35619"/>
      <geometry><box size="0.4475 0.05 0.05"/></geometry>
      <material name="matrice300_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.31643 0.31643 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2667" length="0.01"/></geometry>
      <material name="matrice300_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="0.158215 0.158215 0" rpy="0 0 0.785398"/>
      <geometry><box size="0.4475 0.05 0.05"/></geometry>
      <material name="matrice300_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.31643 0.31643 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2667" length="0.01"/></geometry>
      <material name="matrice300_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.158215 -0.158215 0" rpy="0 0 -2.35619"/>
      <geometry><box size="0.4475 0.05 0.05"/></geometry>
      <material name="matrice300_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.31643 -0.31643 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2667" length="0.01"/></geometry>
      <material name="matrice300_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.7142" length="0.2"/></geometry>
    </collision>
  </link>
  <chaoswarm_airframe>
    <param name="kf_n_per_radps2" value="0.00025118" source="derived: kf = CT rho D^4 / (4 pi^2), CT = 0.10 estimate for a 21-inch low-pitch carbon prop"/>
    <param name="km_nm_per_radps2" value="8.103e-06" source="derived: km = CP rho D^5 / (8 pi^3), CP = 0.038 estimate (figure of merit 0.66)"/>
    <param name="motor_tau_s" value="0.08" source="estimate for a 21-inch prop on a large outrunner"/>
    <param name="max_rotor_speed_radps" value="376.1" source="derived: thrust-to-weight 2.3 at 6.3 kg (9 kg max take-off weight, DJI spec)"/>
    <param name="min_rotor_speed_radps" value="75.22" source="estimate: idle = 0.2 x max rotor speed (4 % of max thrust)"/>
    <param name="drag_coeff_xy_n_per_mps2" value="0.06743" source="derived: drag = weight tan(30 deg) at the 23 m/s top speed"/>
    <param name="drag_coeff_z_n_per_mps2" value="0.1349" source="estimate: 2 x horizontal (plan area of frame and discs)"/>
    <param name="powertrain_efficiency" value="0.83" source="estimate: electric 595 W at hover gives the 55 min of the DJI spec on 548 Wh"/>
    <param name="max_speed_mps" value="23" source="DJI M300 RTK spec sheet: max horizontal speed 23 m/s (S mode)"/>
    <param name="max_tilt_deg" value="35" source="estimate: above the 30 deg needed at top speed"/>
    <param name="battery_wh" value="548" source="DJI spec: 2 x TB60, 274 Wh each"/>
    <param name="rotor_radius_m" value="0.2667" source="DJI 2110 propeller: 21 in diameter"/>
    <param name="blade_solidity" value="0.095" source="estimate: 2 blades, mean chord 0.04 m: s = 2 c / (pi R)"/>
    <param name="profile_drag_coeff" value="0.03543" source="derived: Zeng P0 + Pi at hover equals the shaft power n km w_h^3 (docs/airframes.md)"/>
    <param name="induced_power_factor" value="0.1" source="Zeng, Xu and Zhang 2019, Table I (k = 0.1)"/>
    <param name="fuselage_drag_ratio" value="1.296" source="derived: d0 = 2 drag_coeff_xy / (rho s A), same parasite drag as the body drag"/>
    <param name="rotor_drag_coeff_kg_per_rad" value="6.14e-05" source="derived: blade-element H-force k_h = (s delta / 4) rho pi R^3 (Leishman, PHA ch. 5); no measurement published"/>
    <rotor index="0" x_m="0.31643" y_m="-0.31643" z_m="0" spin="1"/>
    <rotor index="1" x_m="-0.31643" y_m="0.31643" z_m="0" spin="1"/>
    <rotor index="2" x_m="0.31643" y_m="0.31643" z_m="0" spin="-1"/>
    <rotor index="3" x_m="-0.31643" y_m="-0.31643" z_m="0" spin="-1"/>
    <inertia_geometry body_mass_kg="4.5" body_x_m="0.35" body_y_m="0.25" body_z_m="0.2" motor_mass_kg="0.45" source="estimate: 4 x 0.45 kg motor+ESC+prop+outer arm; rest a 0.35 x 0.25 x 0.20 m box"/>
  </chaoswarm_airframe>
</robot>
