"""The machine: parameters, profiles, kinematics, workspace, friction, dynamics, regressor.

May import ``ident.core``.
"""

from ident.model.dynamics import DynamicsResult as DynamicsResult
from ident.model.dynamics import bias_torque as bias_torque
from ident.model.dynamics import forward_dynamics as forward_dynamics
from ident.model.dynamics import inverse_dynamics as inverse_dynamics
from ident.model.dynamics import mass_matrix as mass_matrix
from ident.model.dynamics import torque as torque
from ident.model.dynamics import torque_matrix as torque_matrix
from ident.model.fk_solver import FKResult as FKResult
from ident.model.fk_solver import forward_kinematics as forward_kinematics
from ident.model.leg_kinematics import KinematicsResult as KinematicsResult
from ident.model.leg_kinematics import kinematics as kinematics
from ident.model.leg_kinematics import platform_motion as platform_motion
from ident.model.leg_kinematics import rotation as rotation
from ident.model.params import Conventions as Conventions
from ident.model.params import Params as Params
from ident.model.params import default_params as default_params
from ident.model.profiles import Profile as Profile
from ident.model.profiles import ProfileError as ProfileError
from ident.model.profiles import builtin_profile as builtin_profile
from ident.model.profiles import iso14242_walking as iso14242_walking
from ident.model.profiles import load_profile_csv as load_profile_csv
from ident.model.profiles import sinusoid_profile as sinusoid_profile
from ident.model.workspace import WorkspaceError as WorkspaceError
from ident.model.workspace import WorkspaceReport as WorkspaceReport
from ident.model.workspace import check_workspace as check_workspace
from ident.model.workspace import inverse_kinematics as inverse_kinematics
