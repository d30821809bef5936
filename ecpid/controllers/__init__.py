"""Controllers: the textbook and fair PID baselines and EC-PIDUNN, behind one interface."""

from ecpid.controllers.base import Controller
from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.registry import (CONTROLLER_KINDS, REQUIRED, controller_option_types,
                                       controller_options, make_controller)
from ecpid.controllers.pid import PID

__all__ = ["CONTROLLER_KINDS", "Controller", "ECPIDUNN", "PID", "REQUIRED",
           "controller_option_types", "controller_options", "make_controller"]
