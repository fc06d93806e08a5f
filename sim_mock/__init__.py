"""The mock cell: tissue scene, virtual D405, mock KUKA node, mock electrosurgical unit. Imports ``hardware``."""
