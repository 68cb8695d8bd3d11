"""One module per CLI verb: ``register(subparsers)`` adds the verb, ``func(args)`` runs it."""
