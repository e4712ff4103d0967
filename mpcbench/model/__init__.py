"""The vehicle (true plant and nominal model), the GP residual model and its training data."""
