# pre-commit install   (once per clone; the hooks run the venv's tools, so nothing is fetched)
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (lint, pyproject.toml's rules)
        entry: .venv/bin/ruff check --fix
        language: system
        types_or: [python, jupyter]
      - id: ruff-format
        name: ruff format (the files a commit touches)
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: nbstripout
        name: nbstripout (keep outputs, drop widget state and metadata noise, as the committed notebooks are)
        entry: .venv/bin/nbstripout --keep-output --keep-count
        language: system
        types: [jupyter]
