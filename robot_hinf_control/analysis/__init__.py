"""From recorded runs to numbers and figures (pure core): the numbers of ``analyze_bag``.

Modules: :mod:`.run` (a Run), :mod:`.bag_runs` (a bag to Runs), :mod:`.topics` (which topic
is which), :mod:`.pairing` (commands to states), :mod:`.timelines` (restarts in one bag),
:mod:`.evaluate` (``analyze``), :mod:`.residual` (what needs the true plant), :mod:`.tables`,
:mod:`.metrics`, :mod:`.figures`.

Alignment. A :class:`Run` is the sampled series of one experiment aligned on the
``joint_states`` stamps t_k (docs/architecture.md, "Bag samples at stamp t_k"); every stamped
topic joins by exact stamp (estimates: the latest at or before, for decimated publishing);
``effort_commands`` pair with the state whose stamp their layout label carries
(bag.cdr.CommandEncoder, :func:`_pair_by_stamp`): exact, whatever the controller skipped (it
answers the newest state) or the recorder lost; a skipped state's effort is the one the sim
applied (joint_states effort at k + 1). Commands without the label (older bags, other
controllers) are paired in order, anchored where a command equals bit for bit the effort
applied over the next period (:func:`_pair_commands`), so commands a recorder lost do not shift
the rest. :func:`_loop_report` gives the answered share and the exact lag of every applied
command; :func:`_divergence` the time a plant diverged (the sim's ``diverged_at_s``, or the
first non-finite state), after which :func:`analyze` scores the run up to there. A Run holds the state x_k, errors e1, e2,
the command u_k computed from x_k, the disturbance w(t_k), the estimates thhat_k, the true
parameters, the node parameters and the gain changes. :func:`run_from_bag` builds one from
any conformant rosbag2 MCAP bag (a subset of the interfaces.md topics is fine: what is
missing is reported in ``Run.notes``), :func:`run_from_sim` from a :class:`SimResult`.

:func:`analyze` scores a Run with :func:`metrics.compute_metrics` (so ``run_experiment`` and
``analyze_bag`` print the same numbers) and adds:

* the dissipation residual R(t) = V(t) - V(t0) + int_t0^t |z|^2 - gamma^2 int_t0^t |w|^2 of
  control-law.md §5, V from :func:`storage.storage_series` with the *true* parameters and the
  law rebuilt from the recorded controller parameters; t0 restarts at every change of
  ``/parameter_events`` (node ``controller``) that alters the law: from the first sample
  recorded after the event the law is rebuilt with the changed gains, and its own gamma
  weighs |w|^2. A run passes when max R <= 1e-3 max(V(0), 1), the tolerance of §6.1 for the
  sampled-data variant. Quadrature of a recorded (sampled) run, on the samples' stamps
  (metrics.cumulative_trapezoid / cumulative_held): Iz = int |z|^2 by the **trapezoid rule**
  (z = (e1, e2) is a continuous signal known at the samples: second order in the period),
  Iw = int |w|^2 by **held samples**, sum |w_k|^2 (t_k+1 - t_k) (the sim holds w(t_k) over
  the period that starts at t_k, docs/interfaces.md ``disturbance``, so this sum is the exact
  integral of the w the plant saw, not an approximation of it). The continuous variant's
  run carries its RK4-integrated Iz, Iw instead (§5: the integrals in the integrator state).
* Parameter-estimate error: E(t) = |thhat(t) - theta| over every estimate whose label has a
  true value. Reported: E(T), E(T)/E(0), and the **convergence time** t_c = the first sample
  time after which E stays <= ``CONVERGENCE_FRACTION`` (10 %) of E(0) until the end (None:
  not converged; 0 when E(0) = 0). Theorem 2 runs also report it per estimate vector th1..th6.
* URDF arms (model ``urdf``, control-law.md §7): everything above on the n controlled joints
  of the run, named as the URDF names them (the controller's ``joints``, command order): the
  state x = (q, q') of 2n entries, e1, e2, u, w with n columns, per-joint metrics. V uses B
  of the controller's URDF recorded with the run (``robot_description``, else ``urdf_path``,
  a file or a shipped URDF: urdf_model.resolve_urdf_path) with the *true* standard inertial
  parameters of ``/sim/true_parameters`` matched by label to the law's ``model_labels``.
  The estimate report adds per body (``<link>``) errors and the **model torque error**
  e_tau(t) = Y(q, q', s, s') (thhat - theta) per joint [N m] (:func:`_model_torque_error`):
  of the 10 n standard parameters only some combinations act on the joint torques along a
  given trajectory, so |thhat - theta| need not shrink while the loop's model error does.
  It also reports per body whether the estimate is physically consistent, its pseudo-inertia
  positive definite (control-law.md §7.6): the share of samples where it is not, and the
  smallest eigenvalue (:func:`_consistency_report`).
  The JSON adds ``robot``, ``joints`` and ``per_joint`` (the metrics keyed by joint name).
* Reference time: the controller's ``reference_time`` (``stamp``, or ``first_state``: from
  the first answered state, a real robot's wall-clock stamps) is honoured wherever the
  analysis evaluates the reference (V, a reference not recorded), :func:`_reference_origin`;
  the integrals run over the time since the first stamp (wall-clock seconds as doubles
  resolve only 2.4e-7 s).
* rejected inputs (from ``/diagnostics``: per node its last ``rejected_total``, else the sum
  of its last ``rejected_*`` counters; summed over the nodes) and the achieved loop rate:
  samples per second of stamp time, of recording (log) time, their ratio (real-time
  factor), gaps in the stamps, and the nodes' own ``rate_hz`` (mean) and compute times.
"""
