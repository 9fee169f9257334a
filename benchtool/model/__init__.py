"""Pure math, no I/O: quaternions, the saturating controller, triggering rules, dynamics, mixer, parameters.

API (everything broadcasts over leading axes: q (..., 4), w (..., 3); 1-D arrays work for scalar calls):

- quaternion: scalar-last q = [x y z w]. quat_mul(q, p) = W(p) q (Hamilton), quat_conj, quat_normalize,
  from_mavlink(wxyz) -> xyzw, to_mavlink(q) -> wxyz, from_euler(roll, pitch, yaw) / to_euler(q) (ZYX as
  MAVLink ATTITUDE), error_quaternion(q_body, q_desired) = conj(q_b) o q_d with q4 >= 0,
  body_rate_derivative, error_derivative, integrate_body, rotate.
- params: ControllerParams (fields as controller-vectors.json "params", plus variant "corrected" | "thesis";
  .replace(**kw), to_dict/from_dict, to_board_params/from_board_params with the ETC_ names), TABLE_3_1,
  table_5_1(J1, J2=None), derive(tau_xy_max, tau_z_max, J1, J2, ...). Bad values: ValueError naming the field.
- controller: control(q, w, params) -> ControlOutput(tau, T, D, phi, theta, kappa_xy, kappa_z, d_phi, d_z);
  artificial_torque(q, p); damping(q, w, p); potential_energy(q, p); lyapunov(q, w, J, p);
  lyapunov_rate(q, w, tau, J, p) (V-dot with an applied, possibly held, torque: exact gradient);
  t_star(q, p) (3.13); jacobian_T(q, p, coords="decomposition" (3x5, Appendix A's qx qy qz qp qw) |
  "quaternion" (3x4)); decompose(q), decomposition_coords(q), torque_from_coords(c, p) (5-coordinate form).
  q is the error quaternion; control normalises and sign-fixes it.
- rules: make_rule(name, params, *, alpha=0.1, delta_e=0.1, relative=False, batch_shape=(),
  jacobian_coords="decomposition") -> TriggerRule with reset(), decide(q, w) -> bool | bool array (the first
  sample after reset always updates), commit(q, w, out, mask=None). Names: RULES (= RULE_NAMES).
- dynamics: rigid_body_derivative(q_body, w, tau, J, gyroscopic=True), rk4_step(state (..., 7) = [q_b, w],
  tau, dt, J, substeps=1, gyroscopic=True), OneAxisStand(J_roll, viscous_Nms, coulomb_Nm, mass_kg,
  com_offset_m).step(roll, p, tau_x, dt) -> (roll, p).
- mixer: mix(tau, collective_us, c_T, c_D, d) -> u (..., 4) us above 1000; unmix(u, ...) -> (tau, thrust);
  saturate(u, 100, 600); pwm_us(u) = 1000 + u; roll_mix(tau_x, collective_us, c_T, d) -> (u3, u4).
"""
