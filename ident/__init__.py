"""hipsim.ident: the model of the 2(3PUS+S) manipulator and its identification."""

from ident.xla_options import configure_small_loops

configure_small_loops()  # before JAX starts its CPU client (ident.xla_options)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from ident.dynamics import (  # noqa: E402
    DynamicsResult,
    bias_torque,
    forward_dynamics,
    inverse_dynamics,
    mass_matrix,
    torque,
    torque_matrix,
)
from ident.export import export_fit, feedforward_table, load_fit  # noqa: E402
from ident.fit import FitResult, identify  # noqa: E402
from ident.forward_kinematics import (  # noqa: E402
    FK_CONVERGED,
    FK_MAX_ITER,
    FK_MESSAGES,
    FK_OUTSIDE,
    FK_SINGULAR,
    FKResult,
    forward_kinematics,
    screw_angles_to_displacement,
)
from ident.ident_data import IdentData  # noqa: E402
from ident.kinematics import KinematicsResult, kinematics, platform_motion, rotation  # noqa: E402
from ident.logs import (  # noqa: E402
    LogFormatError,
    RunLog,
    ValidationLimits,
    import_tdms,
    make_meta,
    read_log,
    validate_log,
    write_log,
)
from ident.params import Conventions, Params, default_params  # noqa: E402
from ident.params_io import (  # noqa: E402
    ParamsFileError,
    load_params,
    params_from_json_dict,
    params_to_json_dict,
    save_params,
    validate_params,
)
from ident.profiles import (  # noqa: E402
    Profile,
    ProfileError,
    builtin_profile,
    iso14242_walking,
    load_profile_csv,
    sinusoid_profile,
)
from ident.signal import ident_data_from_log  # noqa: E402
from ident.workspace import (  # noqa: E402
    WorkspaceError,
    WorkspaceReport,
    check_workspace,
    inverse_kinematics,
)

__all__ = [
    "FitResult",
    "IdentData",
    "export_fit",
    "feedforward_table",
    "identify",
    "ident_data_from_log",
    "load_fit",
    "LogFormatError",
    "RunLog",
    "ValidationLimits",
    "import_tdms",
    "make_meta",
    "read_log",
    "validate_log",
    "write_log",
    "DynamicsResult",
    "bias_torque",
    "forward_dynamics",
    "inverse_dynamics",
    "mass_matrix",
    "torque",
    "torque_matrix",
    "Conventions",
    "FKResult",
    "FK_CONVERGED",
    "FK_MAX_ITER",
    "FK_MESSAGES",
    "FK_OUTSIDE",
    "FK_SINGULAR",
    "KinematicsResult",
    "Params",
    "ParamsFileError",
    "Profile",
    "ProfileError",
    "WorkspaceError",
    "WorkspaceReport",
    "builtin_profile",
    "check_workspace",
    "default_params",
    "forward_kinematics",
    "inverse_kinematics",
    "iso14242_walking",
    "kinematics",
    "load_params",
    "load_profile_csv",
    "params_from_json_dict",
    "params_to_json_dict",
    "platform_motion",
    "rotation",
    "save_params",
    "screw_angles_to_displacement",
    "sinusoid_profile",
    "validate_params",
]
