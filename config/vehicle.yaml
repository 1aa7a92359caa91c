# Vehicle model of the plant (eqs 3, 4, 48). The paper's vehicle data [37] is not public:
# these are the 5-DOF underactuated AUV of Pettersen & Egeland (1999) / K. D. Do (2013),
# which has exactly the paper's model structure (the design brief, section 6, a project choice).
/**:
  ros__parameters:
    vehicle:
      m11: 215.0            # kg, surge inertia incl. added mass
      m22: 265.0            # kg, sway
      m33: 265.0            # kg, heave
      m55: 80.0             # kg m^2, pitch
      m66: 80.0             # kg m^2, yaw
      restoring_moment: 69.4  # N m, rho g Nabla GM_L (W = 1813 N, GM_L ~= 0.038 m)
      # eq (48): f_k(k) = delta_1 k + delta_2 |k| k + delta_3 k^3 for k = u, v, w, q, r
      # (the paper's second "delta_1 = 0.2" is delta_3)
      damping_linear: [0.6, 0.6, 0.6, 0.6, 0.6]
      damping_quadratic: [0.3, 0.3, 0.3, 0.3, 0.3]
      damping_cubic: [0.2, 0.2, 0.2, 0.2, 0.2]
      tau_max: [1000.0, 300.0, 300.0]   # N, N m, N m: |tau_u|, |tau_q|, |tau_r|
