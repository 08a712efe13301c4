from services.perception.service import Perception
from shared.runtime import main_for

raise SystemExit(main_for(Perception))
