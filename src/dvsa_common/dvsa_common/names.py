"""Topic, service and node names of the graph (relative to the ``/dvsa`` namespace)."""

NAMESPACE = "/dvsa"

JOINT_STATES = "joint_states"
TORQUE_COMMAND = "torque_command"
ACTUATOR_STATE = "actuator_state"
CLUTCH_STATE = "clutch_state"
REFERENCE = "reference"
DESIRED = "controller/desired"
IDENTIFICATION = "identification"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"

CLAMP = "plant/clamp"
RESET = "plant/reset"
SET_STIFFNESS = "clutch_manager/set_stiffness"
SCHEDULE_STIFFNESS = "clutch_manager/schedule_stiffness"
IDENTIFIER_RUN = "identifier/run"

PLANT = "plant"
CLUTCH_MANAGER = "clutch_manager"
LQR_CONTROLLER = "lqr_controller"
CTC_CONTROLLER = "ctc_controller"
CONTROLLER = "controller"  # the generic node, any registered kind (``-p kind:=NAME``)
IDENTIFIER = "identifier"
RECORDER = "recorder"
