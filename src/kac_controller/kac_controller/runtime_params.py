"""Changing a parameter of a running controller (the agent node's ``set_parameters``, and the
exploration schedule): checked against the declaration and against the value's owner.

The controller names what holds each group (``runtime_holder``, a learner's method: only
learners declare runtime parameters) and who else sets a value (``owned_parameters``).
Only fields declared with ``runtime=True`` (``kac_ros_common.schema.setting``) may change:
learning rates and exploration. A value that a wrapper sets itself (an exploration schedule
owns ``actor.sigma_a`` and ``actor.alpha``) refuses a change, naming its owner, because the
wrapper would overwrite it within a few steps.
"""
from __future__ import annotations

import dataclasses


def _holder(controller, name: str):
    """(object holding a frozen ``config``, field) that the runtime parameter ``name`` changes
    (the learner's ``runtime_holder``: the actor for ``actor.*``, the controller itself for
    ``nac.*`` / ``dqn.*``)."""
    group, field_name = name.split(".", 1)
    holder = controller.runtime_holder(group)
    if holder is None:
        raise ValueError(f"parameter '{name}' cannot change on a '{controller.name}' controller")
    return holder, field_name


def owner_of(controller, name: str) -> str | None:
    """Who sets ``name`` on this controller besides the user (None: nobody)."""
    return controller.owned_parameters().get(name)


def check_runtime_value(controller, name: str, value) -> None:
    """ValueError (naming the parameter and its range) if ``value`` is not allowed, or naming
    the owner if a wrapper sets that value itself (it would overwrite the change)."""
    owner = owner_of(controller, name)
    if owner is not None:
        raise ValueError(f"parameter '{name}' is owned by {owner}: a runtime change would be "
                         "overwritten; change the owner's parameters instead")
    holder, field_name = _holder(controller, name)
    try:
        dataclasses.replace(holder.config, **{field_name: value})  # validates in __post_init__
    except (ValueError, TypeError) as exc:
        raise ValueError(f"parameter '{name}' = {value!r} refused: {exc}") from exc


def apply_runtime_value(controller, name: str, value) -> None:
    """Change a learning rate or an exploration setting of a running controller (its owner's
    path: the exploration schedule calls this for the values it owns)."""
    holder, field_name = _holder(controller, name)
    holder.set_config(dataclasses.replace(holder.config, **{field_name: value}))
