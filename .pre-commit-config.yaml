# pre-commit install   (then every commit runs these; `pre-commit run --all-files` runs them over the tree)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff            # lint with the rule set in pyproject.toml [tool.ruff.lint]
      - id: ruff-format     # the formatter (pyproject.toml [tool.ruff], line length 120)
  - repo: local
    hooks:
      - id: mypy
        name: mypy (contract modules, pyproject.toml [tool.mypy] files)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
