from pipeline.results.render import main

raise SystemExit(main())
