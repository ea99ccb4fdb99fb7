from geovo.cli import main

main()
