"""Print the cost-term table of docs/mission_schema.md from the registry."""

from . import markdown_table

print(markdown_table())
