from services.coordinator.service import Coordinator
from shared.runtime import main_for

raise SystemExit(main_for(Coordinator))
