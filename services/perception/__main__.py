from shared.runtime import main_for

from services.perception.service import Perception

raise SystemExit(main_for(Perception))
