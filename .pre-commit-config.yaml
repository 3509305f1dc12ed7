# The checks `make lint` runs, before each commit (pre-commit install).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: web-lint
        name: eslint and tsc (web)
        entry: sh -c "cd web && npm run lint"
        language: system
        files: ^web/
        pass_filenames: false
