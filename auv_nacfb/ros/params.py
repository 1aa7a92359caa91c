"""ROS 2 parameters of the auv_nacfb nodes: declaration, validation, runtime changes, main().

Every node is started with the same parameter files (``/**: ros__parameters:``), so each
sees the whole configuration tree (vehicle, controller, path, ...). Nested YAML mappings are
dotted parameter names (``controller.nacfb.filter.zeta``).

Start-up (:func:`configure`):

1. the overrides the node was given (``--params-file``, ``-p``) are read, plus the defaults
   of the node-only parameters it asks for (``sim.mode``, ``sim.step_timeout``, ...);
2. each value is type-checked against :data:`PARAMETERS` (a ROS 2 parameter is typed:
   ``5`` is an integer, ``5.0`` a double);
3. the would-be configuration is validated by the core (``Scenario.from_config``, the same
   checks as ``auv-nacfb sim``) and the node's own checks;
4. only then is every parameter declared, with a descriptor built from the table
   (description with unit and range, ``floating_point_range`` / ``integer_range``,
   ``read_only`` for the vehicle's physical constants). A parameter that is in the files
   but not in the table is declared too, with a generic description.

A failure at 2 or 3 raises :class:`~auv_nacfb.core.errors.ConfigError` after logging its one
line ``parameter = value: valid range``; :func:`spin_node` turns it into exit code 2. Nothing
has been published (no parameter event, no topic) at that point.

Runtime ``set_parameters`` (:func:`guard_runtime_changes`): rclpy first applies the
descriptor (read-only, type, range); then the would-be configuration is validated by the
core again and refused with the ConfigError line if invalid (the old value stays). A valid
change is refused with ``<name> takes effect at start-up only; restart the node`` unless
the node allows it (the controller node allows the gains of its active controller, applied
between two steps; see docs/ros_graph.md).
"""

from __future__ import annotations

import array
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_nacfb.config import unflatten
from auv_nacfb.core import validate as cv
from auv_nacfb.core.errors import ConfigError

#: Exit codes of the node executables.
EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_PARAMETERS = 2
EXIT_PITCH_GUARD = 3
EXIT_STARTUP_TIMEOUT = 4

#: Node options: parameters are declared explicitly, from :data:`PARAMETERS`.
NODE_OPTIONS = {'allow_undeclared_parameters': False,
                'automatically_declare_parameters_from_overrides': False}

SIM_MODES = ('lockstep', 'realtime')
START_UP_ONLY = 'takes effect at start-up only; restart the node'
_GENERIC = ('not in the auv_nacfb parameter table (ros/params.py); declared from the '
            'parameter files and validated by the core at start-up')
_RANGE = re.compile(r'^([\[(])\s*(-?inf|[-+0-9.e]+)\s*,\s*(-?inf|[-+0-9.e]+)\s*([\])])$')
_TYPES = {'double': Parameter.Type.DOUBLE, 'double[]': Parameter.Type.DOUBLE_ARRAY,
          'integer': Parameter.Type.INTEGER, 'bool': Parameter.Type.BOOL,
          'string': Parameter.Type.STRING}
_TYPE_TEXT = {'double': 'a floating-point number (write 5.0, not 5)',
              'double[]': 'a list of floating-point numbers (write [1.0, 2.0], not [1, 2])',
              'integer': 'an integer', 'bool': 'true or false', 'string': 'a string',
              'number|string': 'a floating-point number or a string'}
_NOT_GIVEN = object()
_INT64_MAX = 2 ** 63 - 1


@dataclass(frozen=True)
class ParamSpec:
    """One row of the parameter table.

    Attributes
    ----------
    type : str
        'double', 'double[]', 'integer', 'bool', 'string' or 'number|string' (dynamic).
    unit : str
        SI unit ('' when dimensionless).
    valid : str
        Range in interval notation ('(0, 1]', '[0, inf)'); for a list, of each element.
        Open ends are enforced by the core; the descriptor range is the closed interval.
    description : str
    read_only : bool
        Physical constants of the vehicle: fixed once the node runs.
    default : object
        The value used when the parameter files do not set it (node-only parameters);
        absent: the files must set it (the core reports it missing otherwise).
    choices : tuple of str
        For strings: the accepted values (documentation; the core checks them).
    """

    type: str
    unit: str
    valid: str
    description: str
    read_only: bool = False
    default: Any = _NOT_GIVEN
    choices: tuple[str, ...] = ()

    @property
    def has_default(self) -> bool:
        """True if the node can run without the parameter files setting it."""
        return self.default is not _NOT_GIVEN


def _table() -> dict[str, ParamSpec]:
    p = ParamSpec
    pos, nonneg, unit_interval = '(0, inf)', '[0, inf)', '(0, 1]'
    rows: dict[str, ParamSpec] = {
        # --- sim (config/paper_spiral.yaml) ----------------------------------------------
        'sim.dt': p('double', 's', unit_interval, 'control and integration step'),
        'sim.duration': p('double', 's', '(0, 1e6]', 'simulated horizon (>= sim.dt)'),
        'sim.seed': p('integer', '', '[0, inf)', 'seed of the disturbance noise'),
        'sim.initial_state': p('double[]', 'm, rad, m/s, rad/s', '(-inf, inf)',
                               'x(0) = [x, y, z, theta, psi, u, v, w, q, r]'),
        'sim.max_abs_pitch': p('double', 'rad', f'(0, {math.pi / 2!r})',
                               'the run stops when |theta| reaches it (psi_dot = r/cos theta)'),
        'sim.mode': p('string', '', '(-inf, inf)',
                      "lockstep: the plant waits for each step's inputs (simulated time, "
                      '/clock); realtime: wall-clock steps, latest command',
                      default='lockstep', choices=SIM_MODES),
        'sim.step_timeout': p('double', 's', '(0, 3600]',
                              "lockstep: wall time the plant waits for a step's wrench_cmd "
                              'and disturbance before it holds the last ones', default=2.0),
        'sim.startup_timeout': p('double', 's', '(0, 3600]',
                                 'wall time the plant waits for the graph to be connected '
                                 'before step 0', default=10.0),
        'sim.wait_for_odom_subscribers': p(
            'integer', '', '[0, 1000]',
            'subscriptions to /auv/odom the plant waits for before step 0 (0: guidance, '
            'controller and, if enabled, the disturbance generator; add 1 for a recorder)',
            default=0),
        # --- vehicle (config/vehicle.yaml): physical constants, read-only ----------------
        'vehicle.m11': p('double', 'kg', pos, 'surge inertia incl. added mass', True),
        'vehicle.m22': p('double', 'kg', pos, 'sway inertia incl. added mass', True),
        'vehicle.m33': p('double', 'kg', pos, 'heave inertia incl. added mass', True),
        'vehicle.m55': p('double', 'kg m^2', pos, 'pitch inertia incl. added mass', True),
        'vehicle.m66': p('double', 'kg m^2', pos, 'yaw inertia incl. added mass', True),
        'vehicle.restoring_moment': p('double', 'N m', nonneg, 'rho g Nabla GM_L, eq (4)',
                                      True),
        'vehicle.damping_linear': p('double[]', '1/s', nonneg,
                                    'delta_1 of eq (48) for u, v, w, q, r', True),
        'vehicle.damping_quadratic': p('double[]', '1/m', nonneg,
                                       'delta_2 of eq (48) for u, v, w, q, r', True),
        'vehicle.damping_cubic': p('double[]', 's/m^2', nonneg,
                                   'delta_3 of eq (48) for u, v, w, q, r', True),
        'vehicle.tau_max': p('double[]', 'N, N m, N m', pos,
                             'actuator limits |tau_u|, |tau_q|, |tau_r|', True),
        # --- path, guidance, disturbance (config/paper_spiral.yaml) ----------------------
        'path.type': p('string', '', '(-inf, inf)', 'path shape; its sub-section holds the '
                       'geometry', choices=('spiral', 'helix', 'line', 'waypoints')),
        'path.spiral.radius': p('double', 'm', pos, 'spiral radius, eq (46)'),
        'path.spiral.angular_rate': p('double', 'rad', '(-inf, inf)',
                                      'spiral angle per unit path parameter, eq (46)'),
        'path.spiral.depth_rate': p('double', 'm', '(-inf, inf)',
                                    'z per unit path parameter, eq (46)'),
        'path.spiral.depth_offset': p('double', 'm', '(-inf, inf)', 'z at parameter 0'),
        'guidance.reference_speed': p('double', 'm/s', '(0, 20]',
                                      'u_r, speed of the virtual target P along the path'),
        'guidance.initial_parameter': p('number|string', '1', '(-inf, inf)',
                                        'path parameter of P at t = 0, or "nearest"'),
        'disturbance.enabled': p('bool', '', '(-inf, inf)', 'eq (47) disturbances on/off'),
        'disturbance.gain': p('double[]', 'N sqrt(s), N m sqrt(s)', nonneg,
                              'K of eq (47) for u, v, w, q, r'),
        'disturbance.time_constant': p('double[]', 's', pos, 'T of eq (47) for u, v, w, q, r'),
        # --- controller (config/controllers.yaml) ----------------------------------------
        'controller.type': p('string', '', '(-inf, inf)', 'controller of the run',
                             choices=('nacfb', 'smc', 'backstepping')),
        'controller_type': p('string', '', '(-inf, inf)',
                             'nacfb_controller: overrides controller.type ("" = use it)',
                             default='', choices=('', 'nacfb', 'smc', 'backstepping')),
        'controller.nominal_inertia_scale': p('double', '', '[0.1, 10]',
                                              'controller model inertias / true ones'),
        'controller.nominal_damping_scale': p('double', '', '[0, 10]',
                                              'SMC/backstepping model damping / true'),
        'controller.nominal_restoring_scale': p('double', '', '[0, 10]',
                                                'SMC/backstepping model restoring / true'),
    }
    n = 'controller.nacfb.'
    rows.update({
        n + 'sigma': p('double[]', '1/s, 1/m, 1/m', pos, 'sigma_1..3 of eq (14)'),
        n + 'chi_pos': p('double[]', '1/s', pos, 'chi_s, chi_e, chi_h, eqs (19), (31)'),
        n + 'chi_theta': p('double', '1/s', pos, 'chi_theta, eqs (22), (35)'),
        n + 'chi_psi': p('double', '1/s', pos, 'chi_psi, eqs (22), (35)'),
        n + 'chi_vel': p('double[]', '1/s', pos, 'chi_u, chi_q, chi_r, eqs (25)-(27)'),
        n + 'chi_int': p('double[]', '1/s^2', nonneg, 'chi_iu, chi_iq, chi_ir (integral)'),
        n + 'p2': p('double[]', '', pos, 'p21, p22, p23, eqs (40)-(41)'),
        n + 'rbf_centres': p('double[]', '', '(-inf, inf)', 'RBF centres mu_n, eq (1)'),
        n + 'rbf_width': p('double', '', pos, 'RBF width lambda_n, eq (1)'),
        n + 'lambda_w': p('double[]', '', nonneg, 'weight adaptation gains'),
        n + 'delta': p('double[]', '', nonneg, 'weight leakage (sigma modification)'),
        n + 'lambda_eta': p('double[]', '', nonneg, 'robust-bound adaptation gains'),
        n + 'kappa': p('double[]', '', nonneg, 'robust-bound leakage'),
        n + 'eta0': p('double[]', 'N, N m, N m', nonneg, 'initial robust bounds'),
        n + 'mu': p('double[]', 'm/s, rad/s, rad/s', pos, 'tanh widths of the robust terms'),
        n + 'anti_windup': p('bool', '', '(-inf, inf)', 'conditional integration'),
        n + 'coupling_limit': p('number|string', '', pos,
                                'rho of the |s|-scheduled sigma_2,3 (D4); .inf = paper'),
        n + 'lyapunov_scale': p('number|string', 'm', pos,
                                'Delta of the bounded V1 (D5); .inf = paper'),
    })
    s = 'controller.smc.'
    rows.update({
        s + 'sigma': p('double[]', '1/s, 1/m, 1/m', pos, 'sigma_1..3 of eq (14)'),
        s + 'lambda_u': p('double', '1/s', nonneg, 'integral weight of S_u'),
        s + 'c_theta': p('double', '1/s', pos, 'pitch surface slope'),
        s + 'c_psi': p('double', '1/s', pos, 'heading surface slope'),
        s + 'reaching_gain': p('double[]', '1/s', nonneg, 'exponential reaching law gains'),
        s + 'boundary_layer': p('double[]', 'm/s, rad/s, rad/s', pos, 'tanh(S/phi) widths'),
        s + 'switching_margin': p('double[]', 'N, N m, N m', nonneg,
                                  'switching gain above the model-error bound'),
        s + 'disturbance_bound': p('double[]', 'N, N m, N m', nonneg, 'assumed |d| bound'),
        s + 'rho_damping': p('double', '', '[0, 10]', 'relative damping model error bound'),
        s + 'rho_inertia': p('double', '', '[0, 1]', 'relative inertia model error bound'),
        s + 'rho_restoring': p('double', '', '[0, 10]', 'relative restoring error bound'),
        s + 'anti_windup': p('bool', '', '(-inf, inf)', 'conditional integration'),
    })
    b = 'controller.backstepping.'
    rows.update({
        b + 'sigma': p('double[]', '1/s, 1/m, 1/m', pos, 'sigma_1..3 of eq (14)'),
        b + 'chi_theta': p('double', '1/s', pos, 'chi_theta, eq (22)'),
        b + 'chi_psi': p('double', '1/s', pos, 'chi_psi, eq (22)'),
        b + 'chi_vel': p('double[]', '1/s', pos, 'chi_u, chi_q, chi_r'),
        b + 'p2': p('double[]', '', pos, 'p21, p22, p23, eqs (38), (41)'),
        b + 'min_loop_factor': p('double', '', '[0, 1]', 'lower bound on 1 - K_qq, 1 - K_rr'),
    })
    for prefix in (n + 'filter.', s + 'filter.', b + 'limits.'):
        if prefix.endswith('filter.'):
            rows[prefix + 'omega_n'] = p('double', 'rad/s', pos, 'command filter bandwidth')
            rows[prefix + 'zeta'] = p('double', '', unit_interval, 'command filter damping')
        rows[prefix + 'u_limits'] = p('double[]', 'm/s', '(-inf, inf)',
                                      '[min, max] of the surge command u_c')
        rows[prefix + 'theta_limit'] = p('double', 'rad', f'(0, {math.pi / 2!r})',
                                         '|theta_c| limit')
        rows[prefix + 'qr_limits'] = p('double[]', 'rad/s', pos, '|q_c|, |r_c| limits')
    return rows


#: Dotted name -> row. The ranges repeat the core's checks (which stay authoritative).
PARAMETERS: dict[str, ParamSpec] = _table()


def _bounds(valid: str) -> tuple[float, float]:
    match = _RANGE.match(valid)
    if match is None:
        raise ValueError(f'bad range {valid!r} in the parameter table')
    return float(match.group(2)), float(match.group(3))


def descriptor(name: str, spec: ParamSpec | None) -> ParameterDescriptor:
    """Build the ParameterDescriptor of ``name`` (generic when the table has no row)."""
    if spec is None:
        return ParameterDescriptor(name=name, description=_GENERIC, dynamic_typing=True)
    low, high = _bounds(spec.valid)
    unit = f' [{spec.unit}]' if spec.unit else ''
    constraints = []
    if spec.choices:
        constraints.append('one of ' + ', '.join(repr(c) for c in spec.choices))
    elif math.isfinite(low) or math.isfinite(high):
        each = 'each element in ' if spec.type == 'double[]' else 'in '
        constraints.append(each + spec.valid)
    if spec.read_only:
        constraints.append('read-only (physical constant)')
    desc = ParameterDescriptor(name=name, description=spec.description + unit,
                               additional_constraints='; '.join(constraints),
                               read_only=spec.read_only,
                               dynamic_typing=spec.type == 'number|string')
    if spec.type == 'double' and (math.isfinite(low) or math.isfinite(high)):
        desc.floating_point_range = [FloatingPointRange(from_value=low, to_value=high,
                                                        step=0.0)]
    elif spec.type == 'integer':
        desc.integer_range = [IntegerRange(
            from_value=int(low) if math.isfinite(low) else -_INT64_MAX - 1,
            to_value=int(high) if math.isfinite(high) else _INT64_MAX, step=1)]
    return desc


def plain(value: Any) -> Any:
    """Return a parameter value as configuration data (arrays as lists)."""
    if isinstance(value, (array.array, list, tuple)):
        return list(value)
    return value


def _check_type(name: str, value: Any, spec: ParamSpec | None) -> None:
    if spec is None:
        return
    kind = spec.type
    if kind == 'double':
        ok = isinstance(value, float)
    elif kind == 'double[]':
        ok = isinstance(value, list) and all(isinstance(v, float) for v in value)
    elif kind == 'integer':
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == 'bool':
        ok = isinstance(value, bool)
    elif kind == 'string':
        ok = isinstance(value, str)
    else:  # number|string
        ok = isinstance(value, (float, str))
    if not ok:
        raise ConfigError(name, value, f'must be {_TYPE_TEXT[kind]}')


def _is_ros_builtin(node: Node, name: str) -> bool:
    return name.startswith('qos_overrides.') or node.has_parameter(name)


def configure(node: Node, validate: Callable[[dict], Any],
              node_parameters: Iterable[str] = ()) -> Any:
    """Validate and declare the node's parameters; return ``validate(config)``.

    Parameters
    ----------
    node : rclpy.node.Node
        Created with :data:`NODE_OPTIONS`.
    validate : callable
        ``validate(nested_config) -> result``; raises ConfigError on an invalid config.
    node_parameters : iterable of str
        Table names with defaults this node reads even when the files do not set them.

    Raises
    ------
    ConfigError
        A parameter has the wrong type or the configuration is invalid (logged first, one
        line); nothing is declared or published then.
    """
    flat = {name: plain(param.value) for name, param in node._parameter_overrides.items()
            if not _is_ros_builtin(node, name)}
    for name in node_parameters:
        flat.setdefault(name, PARAMETERS[name].default)
    try:
        for name, value in flat.items():
            _check_type(name, value, PARAMETERS.get(name))
        result = validate(unflatten(flat))
        _declare(node, flat)
    except ConfigError as error:
        node.get_logger().error(str(error))
        raise
    return result


def _declare(node: Node, flat: Mapping[str, Any]) -> None:
    for name, value in flat.items():
        spec = PARAMETERS.get(name)
        try:
            node.declare_parameter(name, value, descriptor(name, spec))
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            valid = f'must be in {spec.valid}' if spec is not None else str(error)
            raise ConfigError(name, value, valid) from error


def node_config(node: Node) -> dict:
    """Return the node's configuration: every declared parameter (ROS built-ins aside)."""
    return unflatten(_declared_values(node))


def _declared_values(node: Node) -> dict[str, Any]:
    return {name: plain(param.value)
            for name, param in node.get_parameters_by_prefix('').items()
            if name in node._descriptors and name not in ('use_sim_time',
                                                          'start_type_description_service')
            and not name.startswith('qos_overrides.')}


def guard_runtime_changes(node: Node, validate: Callable[[dict], Any],
                          allowed: Callable[[str], bool] = lambda name: False,
                          on_accept: Callable[[Any], None] | None = None) -> None:
    """Refuse invalid or start-up-only parameter changes (install after :func:`configure`).

    A change is accepted only if the would-be configuration passes ``validate`` and every
    changed parameter satisfies ``allowed(name)``; then ``on_accept(validate(config))`` is
    called. Setting a parameter to its current value is always accepted (a no-op).
    """
    def on_set(parameters: list[Parameter]) -> SetParametersResult:
        current = _declared_values(node)
        flat = dict(current)
        for param in parameters:
            flat[param.name] = plain(param.value)
        try:
            result = validate(unflatten(flat))
        except ConfigError as error:
            return SetParametersResult(successful=False, reason=str(error))
        changed = [p.name for p in parameters if current.get(p.name) != flat[p.name]]
        for name in changed:
            if not allowed(name):
                return SetParametersResult(successful=False, reason=f'{name} {START_UP_ONLY}')
        if changed and on_accept is not None:
            on_accept(result)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def exit_logger(node: Node) -> Any:
    """Return a child of the node's logger that writes to the console only, not /rosout.

    For the counters a node logs while it is destroyed: after SIGINT the context is already
    invalid, and the node's own logger would add an rcl error about /rosout to the line.
    """
    return rclpy.logging.get_logger(f'{node.get_name()}.exit')


@dataclass(frozen=True)
class NodeSettings:
    """Node-only parameters (not read by the batch runner): how the graph runs."""

    mode: str
    step_timeout: float
    startup_timeout: float
    wait_for_odom_subscribers: int

    @classmethod
    def from_config(cls, config: Mapping) -> NodeSettings:
        """Validate ``sim.mode``, ``sim.step_timeout``, ... (defaults when absent)."""
        sec = dict(cv.section(config, 'sim'))
        for name in ('mode', 'step_timeout', 'startup_timeout', 'wait_for_odom_subscribers'):
            sec.setdefault(name, PARAMETERS[f'sim.{name}'].default)
        return cls(mode=cv.choice(sec, 'mode', 'sim', SIM_MODES),
                   step_timeout=cv.number(sec, 'step_timeout', 'sim', low=0.0, high=3600.0,
                                          low_open=True),
                   startup_timeout=cv.number(sec, 'startup_timeout', 'sim', low=0.0,
                                             high=3600.0, low_open=True),
                   wait_for_odom_subscribers=cv.integer(sec, 'wait_for_odom_subscribers',
                                                        'sim', low=0, high=1000))


def spin_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, build the node, spin it and shut down; return the exit code.

    The node may hold a ``finished`` future: spinning stops when it completes and its
    result is the exit code. Exit codes: 0 normal end (also on SIGINT/SIGTERM), 2 bad
    parameters (:class:`ConfigError` from the constructor), others as the node sets them.
    """
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except ConfigError:
            return EXIT_BAD_PARAMETERS   # already logged by configure()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished = getattr(node, 'finished', None)
        if finished is None:
            executor.spin()
            return EXIT_OK
        executor.spin_until_future_complete(finished)
        return finished.result() if finished.done() else EXIT_OK
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    except Exception as error:  # noqa: BLE001 - a timer racing the shutdown (ROS2_WHEELS.md)
        if type(error).__name__ == 'RCLError' and not rclpy.ok():
            return EXIT_OK
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
