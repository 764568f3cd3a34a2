"""hipsim.ident: the model of the 2(3PUS+S) manipulator and its identification.

Sub-packages, each importing only those before it: ``core`` (runtime settings and utilities),
``model`` (the machine), ``logs`` (run-log format), ``fit`` (solvers and results),
``workflow`` (from a run log to fitted models), ``design`` (excitation trajectories for
identification runs), ``track`` (online estimation over long tests). See the README's layout
table.
"""

from ident.core.runtime import configure as _configure

_configure()  # float64 and XLA options, before anything computes (ident.core.runtime)

from ident.core.errors import HipsimError as HipsimError  # noqa: E402
from ident.core.errors import HipsimInputError as HipsimInputError  # noqa: E402
from ident.core.errors import OutputLocationError as OutputLocationError  # noqa: E402
from ident.design.limits import RigLimits as RigLimits  # noqa: E402
from ident.design.optimise import DesignConfig as DesignConfig  # noqa: E402
from ident.design.optimise import DesignInfeasibleError as DesignInfeasibleError  # noqa: E402
from ident.design.optimise import DesignResult as DesignResult  # noqa: E402
from ident.design.optimise import design_excitation as design_excitation  # noqa: E402
from ident.fit.codes import IdentCode as IdentCode  # noqa: E402
from ident.fit.data import (  # noqa: E402
    IdentData as IdentData,
)
from ident.fit.driver import (  # noqa: E402
    identify as identify,
)
from ident.fit.export import export_fit as export_fit  # noqa: E402
from ident.fit.export import load_fit as load_fit  # noqa: E402
from ident.fit.feedforward import (  # noqa: E402
    feedforward_table as feedforward_table,
)
from ident.fit.result import (  # noqa: E402
    FitResult as FitResult,
)
from ident.fit.result import Prior as Prior  # noqa: E402
from ident.fit.solvers import Adam as Adam  # noqa: E402
from ident.fit.solvers import LeastSquares as LeastSquares  # noqa: E402
from ident.fit.solvers import LevenbergMarquardt as LevenbergMarquardt  # noqa: E402
from ident.fit.solvers import WeightedLeastSquares as WeightedLeastSquares  # noqa: E402
from ident.fit.solvers import solver_from_name as solver_from_name  # noqa: E402
from ident.logs.runlog import RunLog as RunLog  # noqa: E402
from ident.logs.runlog import make_meta as make_meta  # noqa: E402
from ident.logs.runlog import read_log as read_log  # noqa: E402
from ident.logs.runlog import validate_log as validate_log  # noqa: E402
from ident.logs.runlog import write_log as write_log  # noqa: E402
from ident.logs.tdms import (  # noqa: E402
    import_tdms as import_tdms,
)
from ident.logs.validate import LogFormatError as LogFormatError  # noqa: E402
from ident.logs.validate import ValidationLimits as ValidationLimits  # noqa: E402
from ident.model.dynamics import DynamicsResult as DynamicsResult  # noqa: E402
from ident.model.dynamics import bias_torque as bias_torque  # noqa: E402
from ident.model.dynamics import forward_dynamics as forward_dynamics  # noqa: E402
from ident.model.dynamics import inverse_dynamics as inverse_dynamics  # noqa: E402
from ident.model.dynamics import mass_matrix as mass_matrix  # noqa: E402
from ident.model.dynamics import torque as torque  # noqa: E402
from ident.model.dynamics import torque_matrix as torque_matrix  # noqa: E402
from ident.model.fk_solver import FKCode as FKCode  # noqa: E402
from ident.model.fk_solver import FKResult as FKResult  # noqa: E402
from ident.model.fk_solver import forward_kinematics as forward_kinematics  # noqa: E402
from ident.model.leg_kinematics import KinematicsResult as KinematicsResult  # noqa: E402
from ident.model.leg_kinematics import kinematics as kinematics  # noqa: E402
from ident.model.leg_kinematics import platform_motion as platform_motion  # noqa: E402
from ident.model.leg_kinematics import rotation as rotation  # noqa: E402
from ident.model.params import Conventions as Conventions  # noqa: E402
from ident.model.params import Params as Params  # noqa: E402
from ident.model.params import default_params as default_params  # noqa: E402
from ident.model.params_io import ParamsFileError as ParamsFileError  # noqa: E402
from ident.model.params_io import load_params as load_params  # noqa: E402
from ident.model.params_io import params_from_json_dict as params_from_json_dict  # noqa: E402
from ident.model.params_io import params_to_json_dict as params_to_json_dict  # noqa: E402
from ident.model.params_io import save_params as save_params  # noqa: E402
from ident.model.params_io import validate_params as validate_params  # noqa: E402
from ident.model.profiles import Profile as Profile  # noqa: E402
from ident.model.profiles import ProfileError as ProfileError  # noqa: E402
from ident.model.profiles import builtin_profile as builtin_profile  # noqa: E402
from ident.model.profiles import fourier_profile as fourier_profile  # noqa: E402
from ident.model.profiles import iso14242_walking as iso14242_walking  # noqa: E402
from ident.model.profiles import load_profile_csv as load_profile_csv  # noqa: E402
from ident.model.profiles import sinusoid_profile as sinusoid_profile  # noqa: E402
from ident.model.profiles import write_profile_csv as write_profile_csv  # noqa: E402
from ident.model.workspace import WorkspaceError as WorkspaceError  # noqa: E402
from ident.model.workspace import WorkspaceReport as WorkspaceReport  # noqa: E402
from ident.model.workspace import check_workspace as check_workspace  # noqa: E402
from ident.model.workspace import inverse_kinematics as inverse_kinematics  # noqa: E402
from ident.track.data import specimen_mu as specimen_mu  # noqa: E402
from ident.track.data import track_data_from_log as track_data_from_log  # noqa: E402
from ident.track.kalman import ekf_step as ekf_step  # noqa: E402
from ident.track.kalman import kf_scan as kf_scan  # noqa: E402
from ident.track.kalman import kf_step as kf_step  # noqa: E402
from ident.track.stream import track_logs as track_logs  # noqa: E402
from ident.track.tracker import Tracker as Tracker  # noqa: E402
from ident.track.tracker import TrackerConfig as TrackerConfig  # noqa: E402
from ident.workflow.identify_run import IdentifyRun as IdentifyRun  # noqa: E402
from ident.workflow.identify_run import identify_log as identify_log  # noqa: E402
from ident.workflow.identify_run import torque_timing_check as torque_timing_check  # noqa: E402
from ident.workflow.prepare import LogConsistencyError as LogConsistencyError  # noqa: E402
from ident.workflow.prepare import PrepConfig as PrepConfig  # noqa: E402
from ident.workflow.prepare import check_attitude as check_attitude  # noqa: E402
from ident.workflow.signal import (  # noqa: E402
    ident_data_from_log as ident_data_from_log,
)
