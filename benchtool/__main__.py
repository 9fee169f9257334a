from benchtool.cli import main

raise SystemExit(main())
