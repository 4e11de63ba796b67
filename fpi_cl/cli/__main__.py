from fpi_cl.cli.app import main

main()
