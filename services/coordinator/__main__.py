from shared.runtime import main_for

from services.coordinator.service import Coordinator

raise SystemExit(main_for(Coordinator))
