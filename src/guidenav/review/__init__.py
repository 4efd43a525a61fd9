"""The trainer's route review page (``guidenav map review``): see, clean and annotate a route."""
