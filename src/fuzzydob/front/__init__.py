"""What a person uses: the command line, run folders and reports, figures, python-control interop."""
