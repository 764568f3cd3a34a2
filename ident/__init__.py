"""hipsim.ident: the model of the 2(3PUS+S) manipulator and its identification.

Sub-packages, each importing only those before it: ``core`` (runtime settings and utilities),
``model`` (the machine), ``logs`` (run-log format), ``fit`` (solvers and results),
``workflow`` (from a run log to fitted models). See the README's layout table.
"""

from ident.core.runtime import configure as _configure

_configure()  # float64 and XLA options, before anything computes (ident.core.runtime)

from ident.fit.data import (  # noqa: E402
    IdentData as IdentData,
)
from ident.fit.driver import (  # noqa: E402
    identify as identify,
)
from ident.fit.export import export_fit as export_fit  # noqa: E402
from ident.fit.export import load_fit as load_fit
from ident.fit.feedforward import (  # noqa: E402
    feedforward_table as feedforward_table,
)
from ident.fit.result import (  # noqa: E402
    FitResult as FitResult,
)
from ident.logs.runlog import RunLog as RunLog  # noqa: E402
from ident.logs.runlog import make_meta as make_meta
from ident.logs.runlog import read_log as read_log
from ident.logs.runlog import validate_log as validate_log
from ident.logs.runlog import write_log as write_log
from ident.logs.tdms import (  # noqa: E402
    import_tdms as import_tdms,
)
from ident.logs.validate import LogFormatError as LogFormatError  # noqa: E402
from ident.logs.validate import ValidationLimits as ValidationLimits
from ident.model.dynamics import DynamicsResult as DynamicsResult  # noqa: E402
from ident.model.dynamics import bias_torque as bias_torque
from ident.model.dynamics import forward_dynamics as forward_dynamics
from ident.model.dynamics import inverse_dynamics as inverse_dynamics
from ident.model.dynamics import mass_matrix as mass_matrix
from ident.model.dynamics import torque as torque
from ident.model.dynamics import torque_matrix as torque_matrix
from ident.model.fk_solver import FK_CONVERGED as FK_CONVERGED  # noqa: E402
from ident.model.fk_solver import FK_MAX_ITER as FK_MAX_ITER
from ident.model.fk_solver import FK_MESSAGES as FK_MESSAGES
from ident.model.fk_solver import FK_OUTSIDE as FK_OUTSIDE
from ident.model.fk_solver import FK_SINGULAR as FK_SINGULAR
from ident.model.fk_solver import FKResult as FKResult
from ident.model.fk_solver import forward_kinematics as forward_kinematics
from ident.model.leg_kinematics import KinematicsResult as KinematicsResult  # noqa: E402
from ident.model.leg_kinematics import kinematics as kinematics
from ident.model.leg_kinematics import platform_motion as platform_motion
from ident.model.leg_kinematics import rotation as rotation
from ident.model.params import Conventions as Conventions  # noqa: E402
from ident.model.params import Params as Params
from ident.model.params import default_params as default_params
from ident.model.params_io import ParamsFileError as ParamsFileError  # noqa: E402
from ident.model.params_io import load_params as load_params
from ident.model.params_io import params_from_json_dict as params_from_json_dict
from ident.model.params_io import params_to_json_dict as params_to_json_dict
from ident.model.params_io import save_params as save_params
from ident.model.params_io import validate_params as validate_params
from ident.model.profiles import Profile as Profile  # noqa: E402
from ident.model.profiles import ProfileError as ProfileError
from ident.model.profiles import builtin_profile as builtin_profile
from ident.model.profiles import iso14242_walking as iso14242_walking
from ident.model.profiles import load_profile_csv as load_profile_csv
from ident.model.profiles import sinusoid_profile as sinusoid_profile
from ident.model.workspace import WorkspaceError as WorkspaceError  # noqa: E402
from ident.model.workspace import WorkspaceReport as WorkspaceReport
from ident.model.workspace import check_workspace as check_workspace
from ident.model.workspace import inverse_kinematics as inverse_kinematics
from ident.workflow.signal import (  # noqa: E402
    ident_data_from_log as ident_data_from_log,
)
