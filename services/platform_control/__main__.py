"""``python -m services.platform_control``."""

from services.platform_control.service import PlatformControl
from shared.runtime import main_for

if __name__ == "__main__":
    raise SystemExit(main_for(PlatformControl))
