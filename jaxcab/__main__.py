from jaxcab.cli import main

raise SystemExit(main())
