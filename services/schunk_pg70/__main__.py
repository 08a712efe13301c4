from services.schunk_pg70.service import main

raise SystemExit(main())
