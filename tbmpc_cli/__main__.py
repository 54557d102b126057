from tbmpc_cli.cli import main

main()
