"""The machine: parameters, profiles, kinematics, workspace, friction, dynamics, regressor.

May import ``ident.core``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "DynamicsResult": "ident.model.dynamics",
    "bias_torque": "ident.model.dynamics",
    "forward_dynamics": "ident.model.dynamics",
    "inverse_dynamics": "ident.model.dynamics",
    "mass_matrix": "ident.model.dynamics",
    "torque": "ident.model.dynamics",
    "torque_matrix": "ident.model.dynamics",
    "FKResult": "ident.model.fk_solver",
    "forward_kinematics": "ident.model.fk_solver",
    "KinematicsResult": "ident.model.leg_kinematics",
    "kinematics": "ident.model.leg_kinematics",
    "platform_motion": "ident.model.leg_kinematics",
    "rotation": "ident.model.leg_kinematics",
    "Conventions": "ident.model.params",
    "Params": "ident.model.params",
    "default_params": "ident.model.params",
    "Profile": "ident.model.profiles",
    "ProfileError": "ident.model.profiles",
    "builtin_profile": "ident.model.profiles",
    "iso14242_walking": "ident.model.profiles",
    "load_profile_csv": "ident.model.profiles",
    "sinusoid_profile": "ident.model.profiles",
    "WorkspaceError": "ident.model.workspace",
    "WorkspaceReport": "ident.model.workspace",
    "check_workspace": "ident.model.workspace",
    "inverse_kinematics": "ident.model.workspace",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ident.model", globals(), _EXPORTS)
