from maaip.cli import main

main()
