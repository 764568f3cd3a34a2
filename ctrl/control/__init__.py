"""Controllers as pure init/update pieces, rate estimators, and python-control gain design.

May import ``ident`` and ``ctrl.rig`` (its signal types).
"""

from ctrl.control.controllers import augmented_friction as augmented_friction
from ctrl.control.controllers import augmented_oracle as augmented_oracle
from ctrl.control.controllers import augmented_pd as augmented_pd
from ctrl.control.controllers import augmented_rigid as augmented_rigid
from ctrl.control.controllers import computed_torque_friction as computed_torque_friction
from ctrl.control.controllers import computed_torque_oracle as computed_torque_oracle
from ctrl.control.controllers import computed_torque_rigid as computed_torque_rigid
from ctrl.control.controllers import controller_bank as controller_bank
from ctrl.control.controllers import plain_pd as plain_pd
from ctrl.control.controllers import plain_workspace_pd as plain_workspace_pd
from ctrl.control.gains import GainDesign as GainDesign
from ctrl.control.gains import design_gains as design_gains
