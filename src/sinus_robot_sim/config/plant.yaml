# Nominal parameters of the slave plant (sinus_robot_sim.dynamics.PlantParams).
# SI units throughout. Every key is required; unknown keys are rejected.
# 4-element lists are in joint order: [translation, rotation, deflection, gripper].
# "Table 1" is Table 1 of the paper (seed/000_ebc2c2b058b9dc00.txt); values marked
# "assumption" are not given by the paper and were sized for a small surgical drive.

# --- masses and inertias ------------------------------------------------------------
carriage_mass: 0.30            # kg; assumption: carriage with rotation stage, two cable drives
rotation_hub_inertia: 4.0e-6   # kg*m^2; assumption: hollow shaft + module mount about the axis
module_mass: 1.5e-3            # kg; assumption: 17 stainless discs of 4 mm diameter (Table 1), ~40 % solid
gripper_mass: 0.6e-3           # kg; assumption: stainless gripper, 10 mm long (Table 1)
gripper_jaw_inertia: 1.0e-9    # kg*m^2; assumption: two jaws of ~0.1 g at ~2 mm from the hinge
motor_rotor_inertia: [5.0e-8, 2.0e-8, 2.0e-8, 2.0e-8]  # kg*m^2; assumption: 16 mm / 10 mm coreless DC motor rotors incl. gearhead input

# --- geometry (Table 1) -----------------------------------------------------------------
module_length: 0.030           # m; Table 1: length of the continuum module
gripper_length: 0.010          # m; Table 1: gripper length
backbone_outer_diameter: 0.508e-3  # m; Table 1: NiTi tube outer diameter
backbone_inner_diameter: 0.305e-3  # m; Table 1: NiTi tube inner diameter

# --- backbone and springs --------------------------------------------------------------
# Superelastic NiTi: austenite ~75-83 GPa, martensite ~28-41 GPa (Duerig, Pelton, Stoeckel,
# "An overview of nitinol medical applications", Mater. Sci. Eng. A 273-275 (1999) 149-160).
# Bending to the 5.8 mm minimum radius strains the tube surface to 0.254/5.8 = 4.4 %, where
# stress-induced martensite forms, so an apparent modulus between the two phases is used.
# I_area = pi (OD^4 - ID^4) / 64 = 2.84e-15 m^4; E I / L = 4.7e-3 N*m/rad (derived in code).
backbone_youngs_modulus: 5.0e+10 # Pa; material data above
gripper_spring_stiffness: 2.0e-4 # N*m/rad; assumption: jaw return spring, closes the jaws (rest at 0 rad)
gravity: 9.81                    # m/s^2; standard gravity, along -z of the REP 103 base frame

# --- transmissions ---------------------------------------------------------------------
lead_screw_lead: 2.0e-3          # m/rev; assumption: M4-size lead screw on the translation motor
rotation_gear_ratio: 16.0        # motor rad per hub rad; assumption: planetary gearhead
deflection_gear_ratio: 64.0      # motor rad per drum rad; assumption: planetary gearhead
deflection_pulley_radius: 3.0e-3 # m; assumption: deflection cable drum radius
deflection_cable_offset: 1.4e-3  # m; assumption from Table 1: 0.6 mm holes in the 4 mm disc, hole centre 1.4 mm from the neutral axis (NiTi tube)
rotation_cable_coupling: 1.0e-4  # m/rad; assumption: deflection cable travel per hub rad (cable runs from the carriage through the hollow hub)
gripper_gear_ratio: 64.0         # motor rad per drum rad; assumption: planetary gearhead
gripper_pulley_radius: 3.0e-3    # m; assumption: gripper cable drum radius
gripper_jaw_pulley_radius: 1.0e-3 # m; assumption: gripper cable (Table 1: 0.2 mm) travel per jaw rad
gripper_cable_offset: 0.3e-3     # m; assumption: gripper cable offset from the neutral axis (travel per bending rad)
cable_friction_coefficient: 0.10 # 1; assumption: capstan friction of stainless cable in stainless holes, exp(-mu theta)
efficiency: [0.35, 0.70, 0.70, 0.70]  # 1; assumption: small lead screw ~0.35, two-stage planetary gearheads ~0.7

# --- friction and brake (joint side) -----------------------------------------------------
viscous_friction: [5.0, 1.0e-4, 2.0e-4, 5.0e-5]   # N*s/m, N*m*s/rad x3; assumption
coulomb_friction: [1.0, 2.0e-3, 2.0e-3, 5.0e-4]   # N, N*m x3; assumption (guides, seals, cables in holes)
coulomb_velocity_scale: [1.0e-3, 0.05, 0.05, 0.05] # m/s, rad/s x3; numerical: tanh smoothing of Coulomb friction
brake_damping: [2000.0, 0.05, 5.0, 0.1]          # N*s/m, N*m*s/rad x3; assumption: holding brake as strong damping;
                                                  # the backbone's 22 mN*m at 270 deg makes the braked module creep < 5 mrad/s

# --- actuator limits (motor shaft) -------------------------------------------------------
torque_limit: [0.020, 0.010, 0.005, 0.005]  # N*m; assumption: peak torque of each motor, the plant clips here;
                                            # deflection: 0.005 N*m pulls the 0.36 mm cable (Table 1) with ~75 N, below the ~100 N assumed breaking load
max_torque: [0.016, 0.008, 0.004, 0.004]      # N*m; controller saturation, 80 % of torque_limit

# --- joint limits ----------------------------------------------------------------------
joint_limits:
  # translation [m] (assumption: insertion stroke), rotation [rad] (-pi),
  # deflection [rad] (Table 1: 0 deg), gripper [rad] (closed)
  lower: [0.0, -3.141592653589793, 0.0, 0.0]
  # translation 40 mm (assumption), rotation +pi, deflection 3*pi/2 (Table 1: 270 deg),
  # gripper pi/3 (assumption: 60 deg jaw opening)
  upper: [0.040, 3.141592653589793, 4.71238898038469, 1.0471975511965976]
