from services.arm_control.service import ArmControl
from shared.runtime import main_for

raise SystemExit(main_for(ArmControl))
