"""What a user writes: problem files, the expression language, reference families and disturbances, and where shipped files are found."""
