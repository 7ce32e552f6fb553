from rtmba.cli import main

raise SystemExit(main())
