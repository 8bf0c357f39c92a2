from escortctl.cli import script

script()
