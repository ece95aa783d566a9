"""The paper-reproduction and research tools: the Section V experiments and their plots,
and the report commands (``python -m service.research.NAME``). Nothing in flight uses
them; the plots need the ``plots`` extra (matplotlib)."""
