"""The Streamlit app (``streamlit run app/main.py``): a thin UI over ``explain``."""
