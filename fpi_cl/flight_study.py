"""`python -m fpi_cl.flight_study`: kept for scripts written against 0.1; the study is
`fpi-cl random-flight` (fpi_cl/studies/random_flight.py)."""
from fpi_cl.studies.random_flight import main

if __name__ == "__main__":
    main()
