"""Parameter handling shared by the ucika_sim nodes, stricter and kinder than rclpy's.

- An integer for a double parameter is taken as that double, on the command
  line (``-p publish_rate_hz:=20``, what most users type; rclpy refuses it
  with a traceback) and in ``set_parameters``.
- Any other bad start-up override is one line naming the parameter
  (:class:`~ucika_sim.ros.node_runner.NodeStartupError`), not a traceback.
- ``set_parameters`` with an empty or unknown name is refused by name: rclpy
  tests the names' truth value, so an empty name passes (and is stored) and an
  unknown one is reported as ``[]``.
- A value of the wrong type is refused in one line naming the parameter.

Part of the ROS shell; no model code.
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, ParameterException, ParameterNotDeclaredException
from rclpy.parameter import Parameter

from .node_runner import NodeStartupError


class UnknownParameterError(ParameterNotDeclaredException):
    """A set request names a parameter the node does not have (rclpy's parameter service reports it)."""

    def __init__(self, names):
        Exception.__init__(
            self,
            "; ".join("a parameter name must not be empty" if not name else f"no parameter named {name!r}" for name in names),
        )


def descriptor(description: str, low=None, high=None, integer: bool = False, read_only: bool = False) -> ParameterDescriptor:
    """A parameter's descriptor: its meaning, and its range [low, high] when given (integer or floating point)."""
    result = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and integer:
        result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    elif low is not None:
        result.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return result


def float_descriptor(description: str, low: float, high: float, read_only: bool = False) -> ParameterDescriptor:
    return descriptor(description, low, high, read_only=read_only)


def int_descriptor(description: str, low: int, high: int, read_only: bool = False) -> ParameterDescriptor:
    return descriptor(description, low, high, integer=True, read_only=read_only)


def range_text(descriptor) -> str:
    for bounds in (*descriptor.floating_point_range, *descriptor.integer_range):
        return f"out of range [{bounds.from_value:g}, {bounds.to_value:g}]"
    return ""


class StrictParameters:
    """Mixin for an rclpy Node (before Node in the bases): ``declare`` and a stricter ``set_parameters_atomically``."""

    def declare(self, name, default, descriptor):
        """declare_parameter, taking an integer override for a double and refusing any other bad override in one line."""
        # rclpy offers no public view of the overrides before declaration; the
        # command line gives INTEGER for "20", which a DOUBLE parameter refuses.
        override = self._parameter_overrides.get(name)
        if isinstance(default, float) and override is not None and override.type_ == Parameter.Type.INTEGER:
            self._parameter_overrides[name] = Parameter(name, value=float(override.value))
        try:
            return self.declare_parameter(name, default, descriptor)
        except InvalidParameterTypeException:
            given = Parameter.Type.from_parameter_value(override.value).name.lower()
            expected = Parameter.Type.from_parameter_value(default).name.lower()
            message = f"{name} = {override.value!r} has the wrong type: {given} given, {expected} expected"
        except ParameterException as error:
            value = override.value if override is not None else default
            message = f"{name} = {value!r} is invalid: {range_text(descriptor) or error}"
        raise NodeStartupError(self.get_name(), message)

    def set_parameters_atomically(self, parameter_list):
        """rclpy's (which its set_parameters service calls), with names and types checked first."""
        unknown = [parameter.name for parameter in parameter_list if not parameter.name or not self.has_parameter(parameter.name)]
        if unknown:
            raise UnknownParameterError(unknown)
        coerced = []
        for parameter in parameter_list:
            expected = Parameter.Type(self.describe_parameter(parameter.name).type)
            if expected == Parameter.Type.DOUBLE and parameter.type_ == Parameter.Type.INTEGER:
                parameter = Parameter(parameter.name, value=float(parameter.value))
            elif parameter.type_ not in (expected, Parameter.Type.NOT_SET):
                return SetParametersResult(
                    successful=False,
                    reason=f"{parameter.name} = {parameter.value!r} has the wrong type: "
                    f"{parameter.type_.name.lower()} given, {expected.name.lower()} expected",
                )
            coerced.append(parameter)
        return super().set_parameters_atomically(coerced)
