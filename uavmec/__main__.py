from uavmec.cli import main

main()
