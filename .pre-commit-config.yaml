# Local hooks with the tools of the project's own environment (pip install -e ".[test]"):
# nothing is fetched, so the same check runs offline and in CI (.ci/run).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (the typed rooms of pyproject.toml)
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
