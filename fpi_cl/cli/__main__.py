from fpi_cl.cli import main

main()
