"""Controllers: the textbook and fair PID baselines, EC-PIDUNN, LQR and saved policies,
behind the contracts of ``base`` (one loop, several loops, banks of many), and the
registry of kinds."""

from ecpid.controllers.base import Bank, Controller, MultiLoopController
from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.lqr import LQR
from ecpid.controllers.pid import PID
from ecpid.controllers.policy import MLP, Policy
from ecpid.controllers.registry import (CONTROLLER_KINDS, REQUIRED, controller_option_types,
                                       controller_options, make_controller)

__all__ = ["Bank", "CONTROLLER_KINDS", "Controller", "ECPIDUNN", "LQR", "MLP", "MultiLoopController", "PID",
           "Policy", "REQUIRED", "controller_option_types", "controller_options", "make_controller"]
