from services.localization.service import Localization
from shared.runtime import main_for

raise SystemExit(main_for(Localization))
