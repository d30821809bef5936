from ecpid.cli import main

raise SystemExit(main())
