"""``python -m rectify`` runs the command line."""

from rectify.cli import main

main()
