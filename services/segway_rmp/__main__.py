from services.segway_rmp.service import main

raise SystemExit(main())
