from ohpl.cli import main

raise SystemExit(main())
