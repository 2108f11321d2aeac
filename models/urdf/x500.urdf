<?xml version="1.0"?>
<!-- Holybro X500 (V2) class quadrotor. Every number is sourced in docs/airframes.md; the inertia is derived
     from the <inertia_geometry> stated below (central box + point-mass motors at the rotors). -->
<robot name="x500">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="1.925933e-02" ixy="0" ixz="0" iyy="2.147933e-02" iyz="0" izz="3.827200e-02"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.18 0.12 0.1"/></geometry>
      <material name="x500_body"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0883883 -0.0883883 0" rpy="0 0 -0.785398"/>
      <geometry><box size="0.25 0.025 0.025"/></geometry>
      <material name="x500_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.176777 -0.176777 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="x500_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0883883 0.0883883 0" rpy="0 0 2.35619"/>
      <geometry><box size="0.25 0.025 0.025"/></geometry>
      <material name="x500_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.176777 0.176777 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="x500_prop_ccw"><color rgba="0.2 0.6 0.9 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="0.0883883 0.0883883 0" rpy="0 0 0.785398"/>
      <geometry><box size="0.25 0.025 0.025"/></geometry>
      <material name="x500_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.176777 0.176777 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="x500_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0883883 -0.0883883 0" rpy="0 0 -2.35619"/>
      <geometry><box size="0.25 0.025 0.025"/></geometry>
      <material name="x500_arm"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.176777 -0.176777 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="x500_prop_cw"><color rgba="0.9 0.5 0.2 0.5"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.377" length="0.1"/></geometry>
    </collision>
  </link>
  <chaoswarm_airframe>
    <param name="kf_n_per_radps2" value="1.4207e-05" source="derived: kf = CT rho D^4 / (4 pi^2), CT = 0.11 (static CT of 10-inch props, UIUC propeller data range)"/>
    <param name="km_nm_per_radps2" value="2.3495e-07" source="derived: km = CP rho D^5 / (8 pi^3), CP = 0.045 (static CP, same source; figure of merit 0.65)"/>
    <param name="motor_tau_s" value="0.04" source="estimate for a 2216-class motor with a 10-inch prop"/>
    <param name="max_rotor_speed_radps" value="871.4" source="derived: thrust-to-weight 2.2 (2216 KV920 + 1045 prop on 4S, about 1.1 kg thrust per motor)"/>
    <param name="min_rotor_speed_radps" value="174.3" source="estimate: idle = 0.2 x max rotor speed (4 % of max thrust)"/>
    <param name="drag_coeff_xy_n_per_mps2" value="0.04957" source="derived: drag = weight tan(20 deg) at 12 m/s"/>
    <param name="drag_coeff_z_n_per_mps2" value="0.09914" source="estimate: 2 x horizontal"/>
    <param name="powertrain_efficiency" value="0.82" source="estimate: motor x ESC efficiency 0.82 at hover"/>
    <param name="max_speed_mps" value="12" source="PX4 default MPC_XY_VEL_MAX = 12 m/s"/>
    <param name="max_tilt_deg" value="35" source="PX4 default MPC_TILTMAX_AIR = 45 deg, reduced to 35 for margin"/>
    <param name="battery_wh" value="74" source="4S 5000 mAh LiPo (Holybro recommendation): 14.8 V x 5 Ah"/>
    <param name="rotor_radius_m" value="0.127" source="10-inch propellers (1045)"/>
    <param name="blade_solidity" value="0.1" source="estimate: 2 blades, mean chord 0.02 m: s = 2 c / (pi R)"/>
    <param name="profile_drag_coeff" value="0.04264" source="derived: Zeng P0 + Pi at hover equals the shaft power n km w_h^3 (docs/airframes.md)"/>
    <param name="induced_power_factor" value="0.1" source="Zeng, Xu and Zhang 2019, Table I (k = 0.1)"/>
    <param name="fuselage_drag_ratio" value="3.993" source="derived: d0 = 2 drag_coeff_xy / (rho s A), same parasite drag as the body drag"/>
    <param name="rotor_drag_coeff_kg_per_rad" value="8.40e-06" source="derived: blade-element H-force k_h = (s delta / 4) rho pi R^3 (Leishman, PHA ch. 5); no measurement published"/>
    <rotor index="0" x_m="0.176777" y_m="-0.176777" z_m="0" spin="1"/>
    <rotor index="1" x_m="-0.176777" y_m="0.176777" z_m="0" spin="1"/>
    <rotor index="2" x_m="0.176777" y_m="0.176777" z_m="0" spin="-1"/>
    <rotor index="3" x_m="-0.176777" y_m="-0.176777" z_m="0" spin="-1"/>
    <inertia_geometry body_mass_kg="1.48" body_x_m="0.18" body_y_m="0.12" body_z_m="0.1" motor_mass_kg="0.13" source="estimate: 4 x 0.13 kg motor+ESC+prop+outer arm; rest a 0.18 x 0.12 x 0.10 m box"/>
  </chaoswarm_airframe>
</robot>
