from services.kuka_fri.service import main

raise SystemExit(main())
