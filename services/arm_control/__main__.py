from shared.runtime import main_for

from services.arm_control.service import ArmControl

raise SystemExit(main_for(ArmControl))
