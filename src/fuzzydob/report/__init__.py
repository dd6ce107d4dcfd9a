"""What runs, studies, tuning and theory show: labels and units, figures, and the pages' shared parts."""
