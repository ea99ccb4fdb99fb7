from geovo._entry import main

main()
