from gailjax.cli import console

console()
