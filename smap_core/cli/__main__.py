from smap_core.cli import entry

entry()
