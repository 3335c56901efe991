"""The Streamlit app (``atloc app``, or ``streamlit run app/main.py``): a thin UI over ``explain``."""
