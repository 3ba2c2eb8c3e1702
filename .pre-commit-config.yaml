# pre-commit (https://pre-commit.com): the checks of `make lint`, run with the project's own
# virtualenv so that the versions are those of pyproject's dev extra (`make setup` creates it).
#   .venv/bin/pre-commit install          # then they run on every `git commit`
#   .venv/bin/pre-commit run --all-files  # the same as `make lint`
# Each hook checks the whole tree (pass_filenames: false), as `make lint` does: mypy and
# lint-imports need every module, and the ruff checks are quick.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check .
        language: system
        pass_filenames: false
        types_or: [python, pyi, markdown, toml]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check .
        language: system
        pass_filenames: false
        types_or: [python, pyi, markdown, toml]
      - id: mypy
        name: mypy solver service worker
        entry: .venv/bin/mypy solver service worker
        language: system
        pass_filenames: false
        types_or: [python, pyi, toml]
      - id: lint-imports
        name: lint-imports (one-way layers)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types_or: [python, toml]
