from shared.runtime import main_for

from services.localization.service import Localization

raise SystemExit(main_for(Localization))
