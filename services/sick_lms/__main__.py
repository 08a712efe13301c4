from services.sick_lms.service import main

raise SystemExit(main())
