"""Colour maps as 256-entry lookup tables, so a map is drawn without importing matplotlib (0.3 s).

The tables are matplotlib's own (``colormaps[name](np.arange(256))``, rounded to
8 bits, matplotlib 3.11); a value maps to entry ``floor(x * 256)`` of its
normalized position x in [0, 1], as in matplotlib. Any other matplotlib colormap
name still works through matplotlib itself (:func:`lookup_table`).
"""

from __future__ import annotations

import base64
import zlib

import numpy as np

NAMES = ('viridis', 'plasma', 'inferno', 'magma', 'cividis', 'turbo', 'jet', 'gray', 'hot', 'coolwarm', 'RdBu', 'RdYlBu', 'Spectral', 'bwr', 'seismic', 'PuOr', 'BrBG')
_TABLES = (
    "eNq1mnVUVG/07l9QCcUuTCxAsVBCultEQEFAUhqGoRsJRWnEFhHpEAFBCUkRQRAB6e7unqFmzr7nO3etu9a9v7/vrHcWE+e8797P"
    "8zn7nNkHGbq7MvSaslvvyW7TlmPUkWPSlduuJ7dDX36nofwuI/k9xvJ7TeT3myocMFc4ZKFw2FKB1UrhKEHhmI3CcaLCCVsFNjuF"
    "U/YKpx0VzjopnHNWYHdR4HBVOO+mcMFdnstD/pKH/GVP+Ste8lcfynF7y133luPxkeP1leXzk73hJyvwSEbwsYzQYxlhf2lRf2mx"
    "J1LiT6QknkpJPpWUCpCUCZCQDZSQCxSXDxRXCBJTDBJTChJTDha9FSyqEixyO1hENURYLURYPUToTojQ3VBBjVBBzVABrVAB7dAb"
    "OqE37ofx64bx64Xx6YfxGYTxGobxGoXxPAjjMQ67bhJ+3TT8mln4NfPwaxbh3Jbh3FbhV63DrxLCr9iEXyGGX7ENv2wXftk+/BI+"
    "HMIvOYZfdAq/6BzO5RLO5RrO5RZ+wT38gkf4Bc/w817h5x+Gc3qHc/qEc/qGc/iFczz6b7A/Dmf3D2d/En7uafi5gPCzgeFng8LP"
    "BoedCQk7Exp2JizsdHjY6WdhpyPCTj8PPfWCNl6Gsr0KZXsdwvYmhO1tCNu7ELbIYLb3wSejgk9+CDoZHcT2MYgtJpAtNpAtDh8B"
    "bPEBpxKenkp8ejrpyenkJ2dSnpxJ9T/76fG5tMfsnx+xpz/iyPDjzPA7n+l74YsPV5bPpWzvy18fXvnmdTXH61qu5/U8D948d758"
    "9xvf3QQKXIUKXYSLnEWLncSLHSVKHKRK7WV+2MmV2Sr8JCr9tFEuJ6j8slatsFKvtLxbaaH521yrylSn2kS32lj/zwPDGkPjvwam"
    "f/XNa3Ut6+4T6nSI9Vp2/+45Nmg6N9x1bbzj0ajm1aTq06zi13zLv+Xm01bFoFaFkDa58DbZiHbpl+2Srzsk3nWIRXWKRHcKx3YJ"
    "xnfdSOrmT+3mTeu5ntHDndV79Wvv5dy+i9/7LhT2nS/p5yjrZy/vP1s5cLp64FTNIFvd4ImGweNNQ8dah452DB3pGj7SO8zaP8w6"
    "NMI6OnJkfOTI1OjRmdFj86PHF0dPrIydJI+dWhs7vTl+ljrOvpMpYA9j4H7GoEOMwUcYQo8xhJ1gCD/F8OwMQ8Q5hucc256f3/aC"
    "a9vLS9teXdn2+uq2N9e2veXZ9pZv67sbWyMFtr4X2vpeZGuU2NYP4ls/SG6Nlt7yUWbLR7ktMQpbYhS3xN7cEqdMH6dCH69KH69G"
    "n3CHPkGDPlGTLlGLLlGbLuk+XZIuXbI+XbIhXbIRSjFGKSYoxQylmKNUS5RqhVIJKJWIUm1Rqj1KdaBLdaJLdaZLdaVLdaNL9aBP"
    "9aRPfbgl1XtLqu/WVL+tKY+3pfhvS3nKkBzAmBzIlBzMnBSyPSlsR1I4S+KznYnPdyW82J3wak/8671xb/bHvTsQG3kw5v2hmA+H"
    "P0azRn88Eh179EPcsaj4E+8TTr5PYotMPvUu5fTb1DNv0s6+/nzuVTrHqwzOl5nnX2RdeJ7NFfH14rNvl8JzroTlXg3N4w7Jvxb8"
    "/XpQIU9gEW9gMV9AyY2npQJPfgj6lwk9/in8qFzE75eob4WYT6WE92/Jh1VSXtXSnn9kPGpkPf7KudfKu9UqutYpudTfdP6n7NRw"
    "y7FRxaHptn2zmn2Lul3rHdvWu8Q2DZt2TULHPetOLasuHauu+5bduhY9eua9+mZ9BqZ9Rib9D4wHjI0HTR4MmRoNmRkOWxiMWOqP"
    "WumNWuuNEXTHiffHbXUm7LQn7bUmHe5NOd2bdtacdtGYcb07635n1kN9zlNt3ktt3lt1wef2gq/Kot+txcfKS/43l5/cXA5QWglU"
    "XAlSIIXIk0LlyGGy5GcyqxEyq8+lV19Krb2SXHstsf5WfP2d2Pp7sY0o0Y0PIhsfhTdjhDbjBDfjBSgJApSkG5RkfkoqH+UTL/Uz"
    "DzWdh5p5nfrlGjWbm/r1KjXnKjX3CpZ/Gft+CSu8hBVdxEq4sFIurOwCtfwC9dd5aiUn9TcntZqTWsNB/ctBqWOn1LNTGtgpTeyb"
    "zec2W89ttp/b6Di30XVuvefcei/7Wj/72iD76hD76gg7eYyDPMFBmuQgTXOuzHIuz3EuL3AuLXEurnAsktgXVs8trJ9GaCsd2kZH"
    "x0BHx0RPt52enoWeftcW+j1bt+zbuuXAtq2HGbYeYdx2jGnbCWYGtu2MZ3YwnmNh4tjJdGEX88U9zJf3bufet/36gR28B3fcOLRD"
    "kJVF5AiL2DEWyeMs0idZZNlYFE6zKJ1lUT7HcpuDRe38jjsXdmhc3HHv8g7tq9vvX9uue327Pu92A35mIwHmB4LMxsLMJqLMpmLM"
    "ZhLbzaW2W8hst5Ddbim/w0pxh5USi7Uyi/WtnYTbOwlquwjqu2zu7rbR2G1zbw9Rew9RZy9Rdx9Rbx/RYD/RaD/xwQGiyUGi6UGi"
    "+SGi5SGi1WEigZVow0q0PUK0P0J0OEp0Okp0PkZ0PW7jdtzG44SN1wmbhydtfE4SfNkIj04R/E9ZPzltHXDaOvCMVfAZq9CzlmFn"
    "LZ+ds4xgt3jBbvGSw/w1h/lbTrN3nGbvz5tGXTCJvmASw2Ucy2Ucf/FBwiWjpEuGyZcNU68YfLqi//mqfga3Xia3bta1+9nXdb5d"
    "18nh0c7j1crnu1fAp1nIr1F8426JwJ0fguplQmo/hVR/Cd+uEFH5LXqrSky5WvxmjYTSX0nFWimFemn5fzJyDbKyTXIyzfLSLQpS"
    "rUqS7TfFO5TFOm+JdqmIdKsK96oJ9akL9N+5MaDBP6jJN3SPd1ibZ0Tn2qgu95je1XH9KxOGlyeNLk4Zc02bXJg2Oz9jzjFryT5n"
    "dW6ecHaeeHrB9tSiPdui44klp+PLLseW3Y6suLOSPA+THh4kex8g++5ffbRv1X/P2pPdawG71oJY1kN2rIduXw9n3ohg2njBuPGK"
    "cfMNw+Zbhs1Ihs0ohs1oRkoMIyWOiZLATEnaTklmoaTupKTtpqTvpWTuo2QdoHw9RMlh3cw7uvn9xGYh22bx6c3SsxtlHBvl5zcq"
    "uDZ+X16vurr+5/r6X761uhtr/4RWG0VXmyXIrdLkdjlSpyKpW3ml9/ZK/52VQc3lYZ3lUb2lMaOlCdOlKcvFGZvFWfvFeefFRfel"
    "pYdLK4+WSU+XycEra+Gk9RfkjTdrm+/XKdEb1DgKJP7f/DPT0++gp9+5ZcvuLTj/W3H+DzFsY2XYdpSR4TgT40lmxlPbmc7sYD7H"
    "wsyxc/uFXTsu7tlxeS/L1X07r+3fyXtgF//BXQKHdguz7hY9skf86B6p43tkTuyVP7lX8dTem6f3qpzZq3pu3x32fRqc+7Qu7NXh"
    "2qt7aa/B5b1GV/caX9tryrPHnHePJf8ea4E9BMHdROHddqK77cV3O0jsdpLa7Syz20V2j6v8HjfFPW5Ke9yV93qo7PW8vc9TbZ+X"
    "+n6vu/sfah54eO+gt/ZBb51D3rqHfPQO+xiw+hiy+j444mty1Nf0qK/5MV+L435Wx/2sT/jZnPAjnvSzY/NzYPNzPOXnfNrP5bSf"
    "2xk/9zOPPM8+8jr7yPvcI1/2R37sfo85/Pw5/J5y+gVy+gWd9wu54Bd6wS+cyy+Cy+/5Rb+XF31fXfJ9c8n33WXfyMu+UVd8Plzx"
    "+XjVJ/aqTxy3dwK3d9I17+RrD1OvP0zjefiZxyuD1yuT1zOLz/Mrn+c3fo9cfo/8G+7fb7gXCrgVC7qVCLr+EHItE3IpF3auEHGu"
    "FHGqEnWsFnOsEXOoFbevk7D/J2HXIGnbJGXbLE1slbFpkyV0yBI65ay75a16FCz7FC36lSwGlM2HbpkNq5iO3DYZVTUZVzeeuPNg"
    "8u6DKU2j6XuGM1qGszoGc/f15/X0Fwz0Fw31lh7oLZnoLpvqrpjrrljqkqx1yQRdMlF31U531UF3zUl3zUV33U1v3V1v3VNv46H+"
    "ho/+hp/B5mODzSeGmwFGlCAjSvADSqgxJdyEEmFKfWFGfWVOfWNBfWdJfW9FjbLGoglYjA0WR8QSbLEkeyzFAfvkiKU5YekuWKYr"
    "luWGffXAcjyxPC8s3xsr8MGK/LCSR9gPf+znE6w8AKsIxH4HY9WhWE0YVvsMq4vA/r3AGl9hza+x1rdYeyTW8Z7a9YHa85HaF0sd"
    "iKMOJVCHk6ijKdTxT9TJNOp0OmUmkzKXRVn4SlnKoazkUcjfKasFlPUiymYJhfoDnVFBZ2+jc2qI/Q5iv4s4NBGnFjqvjc7fRxf0"
    "EJcB4jJCFx+gSybokhm6bIGuWKErBHTVBnHbIm47dA0f9nTX7bfx2DPx2LHw2u3ms9vHZ3eA3+7QDTvWG7ZHBWyPC9qeFLI9JWR7"
    "Wph4VoR4ToTIIUrkFCNeECdyidtclLC5LGlzRdLmqpTNNWmb69I2PDI2vLIEPlkCvxxBQJ4gqEAQUiAIKxJElAiiSgSxmwRxZYKE"
    "MkHyFkFKhSCtQpC5TZBVJcipEeTVCArqBMU7BKU7hJt3CcoahFsaBBVNwu17BNV7BDUtG3Vtmzs6Nnd1bDTu22jo2mjq2tzTs9HS"
    "t9HWJ+oYEO8bEnWNiHpGRP0HRH1jWwNjW0MTWyNT2wemtsZmdibmdqYW/w0zSztzK3sLK3tLa3srgr21jQMBH0QHG1sHoq2jrZ2j"
    "nb2jvYOTAz4cnRydnJ2cnPGHi4uLqys+XN3cXN3dXT083Dw93Lw83R56uXnj46Gbj7ebr4+bn4/bI1/3x37u/o/cnzxyf/rYPcDf"
    "LfCJW9ATt+CnbiEBbqGBbmGBbuFBbs+C3SJC3J6HuL0IdXsR5vYy3O1VuOvrZ65vIlzfPnd998I18oXr+5cuUa9cPrx2iX7t8vGN"
    "S8xb59h3znGRzvGRzgnvnRKjnJI+OCV/cEqJdkz96PgpxjEt1vFzrEN6nENGvENmgv2XRPusJPvsJLtvyXY5Kba5qbZ5n2zzPxG/"
    "pxELPtsUptsUZdgUZxJKMgmlX6x/ZFmXZVv9/GpV/s3y1zfLihyLylyL33nmVfnm1d/N/hSY/i0wrS00qSsyri82/lfyoKH0QeMP"
    "o6Yyw+Yyg5afBq3l+m2/9NordDsrdbt+3++u0ump1u6t1ur7o9Vfc2/gr+ZgrcZQ3d2R+juj/9THGtTGG1Unmm5PNqtMNStPt9yc"
    "bVWaa1Ocb1dY6JBb7JRd6pJZ7pYi9UiSe8VX+8TW+kXWB4Q2BwUoQ/zUYV5shBcb5cPG+LEJAe59wtcPSvOwKvEeU+M7qcV/2uDG"
    "OTMBThtBLkehy+7CV31Frj8V5QsRE3guLvxWXOyDhES8pHSKpFy6lGK21M1caZVCGbUfMnd/yWhWyWr/ldX9J6vfLGfUJmfSJWfW"
    "K2c5IGc9LE8ck7eflHeclneZk3dbkPdcknu4IudLlnu0JvdkQy5gUzaYIhtKlXmGST/HpF6B5BuQiASxKEz0IyYcSxVKoAgkbd5I"
    "3eD7vMaTsXrtC+nq15UrOUuX8he4CubOF09zlk6yl42f/TVypnLoVFU/25/ek3+7jtd1HGtoPdrUdLSl4UhrHWt7DWtnNWt3JWtv"
    "OWtfGetAyZGhoiPDBUdH8o6P5ZwY/8o2+eXUVPqZ6TT2mRTOuUSu+bhLCx+vLkZdX3rHt/xKYOW5CClcnBwsvRogt+avtOarsv5Q"
    "fcNDY8NFe9NRj2JrRCGYUi0tqWY22AN7zMAZ03XHtB+Cpi/c8Qe1QFAJgZvPQPEFyL/BZCIxqQ+YRAxVPI4qmkgRSaEIfdoUTN8U"
    "+LJxI3udP2eNP3+Vr4DMV0ziLV3h/bnM+2uR9/cCb/U8799Z3roZ3oYp3qZJvpZxvvZRvs4R/u4h/t6BG/39NwZ7bwx3C4x2Coy3"
    "C062Ck43C840Cs39E5qvE1r8K7T0R2ilSohUKUT+JbT6U2itVHC9WHCjUHDzu8Bm3g3KN35KNj81k4+azot94sFSrmOJ17A4buzj"
    "VSzqMhZ5CXtzEXvJhUVcoIZxUoM5KAHsFP+zm35nNr1Pb3iyrbudXHc+seZwfNX2KJlwhGTJumJ2eNn44JLhgUW9/Qv3981r7Z3V"
    "2DNzZ/e06q4plZ0TN1nGFVlG5XeMyG4fkt4+KMncL87UK8rUI8zYJcjYcYOhjY+hhWdb07VtDVe31V/eWntxaw3X1urzWyo5tvxi"
    "3/LzLH3pafriU/QFJ+nzT9DnHKP7epTuCytd+mG6T4foUg7QJe6ni9tH93EPXdRuune76F7vpHuxgy58O10IM30gE/0TRno/Bnrv"
    "bfQeW7cg5IuQP0JBCIUh9AKhNwhFIRSDEH5plIpQBkJfEcpDqAihHwhVIFSNUB1CjQi1IdSFUD9CwwhNIDSL0CJCZIQ2EIL/a2wF"
    "xASIBdAeQAcAsQI6DugUoHOAzgO6BIgbEC8gAUAigCQAyQBSAKQMSBXQXUBagHQBGQIyAWQBiADIDpATIDdAXoB8AfkDCgQUCigC"
    "0CtA7wB9ABQLKBFQKqB0QFmAcgB9B1QMqAxQBaBqQLWAGgC1AOoA1IOhgU00skY/scIws8i8MMeyMr17bXw/ZeQQDB6BvuPQzQbt"
    "Z6GFAxovQP0lqOGGKh6o4IefglAqAoUSkC8NOXKQrQgZtyBNFVLuQKImxOpAtB68N4S3xvDKDCKsIMwGgu0gwBEeu4KvBzx8CB6+"
    "4PoYHAPALhhswsAqAsxegfFbMHwPetGgEwuaiXAnBVTT4FYGKGaDXA5I54NEIYiUguBP4K8AnirgroFL9XChETha4Gw7sHXD8T44"
    "MgiHRmD/OOyeBpY5YF6kMKys0a+R0OYiwmYRTCEYQzCEoA9BN4J2BM0IGhDUIqhGUIHgJ4ISBAUI8hB8RZCJ4DOCFAQJCGIQfEDw"
    "DsErBM8RhCEIQvAUwSME3gg8ELgicERgi4CAwAKBCQJDBHoItBFoIFBHoIJACYE8AmkE4giEEQgg4EXAjeAyggsI2BGcQXASwVEE"
    "hxDsRxu7EXkHWmRCs1v/A26EBl8XDcRGGpTVNEB/0GDNo4GbQYM4kQZ0FA3uFzTQg2jQ4+jjDzo6Onp6+i1btmzdunXbtm0MDAyM"
    "jIxMTEzMzMzbt2/fsWMHCwvLzp07d+3atXv37j179uzdu3ffvn379+8/cODAwYMHDx06dPjwYVZW1iNHjhw9evTYsWPHjx8/ceLE"
    "yZMn2djYTp06dfr06TNnzpw9e/bcuXPs7OwcHBycnJznz5+/cOECFxfXxYsXL126dPny5StXrly9epWbm/vatWvXr1/n4eHh5eXl"
    "4+Pj5+e/ceOGgICAoKCgkJCQsLCwiIiIqKiomJiYuLi4hISEpKSklJSUtLS0jIyMrKysnJycvLy8goKCoqKikpLSzZs3lZWVb926"
    "paKicvv2bVVVVTU1NXV19Tt37ty9e1dDQ0NTU/PevXtaWlra2to6Ojr379/X1dXV09PT19c3MDAwNDQ0MjJ68OCBsbGxiYmJqamp"
    "mZmZubm5hYWFpaWllZWVtbU1gUCwsbEhEom2trZ2dnb29vYODg6Ojo5OtEsf2pUPftnj5u7u7uHh4enp6eXl9fDhQ29vbx8fH19f"
    "Xz8/v0ePHj1+/Njf3//JkydPnz4NCAgIDAwMCgoKDg4OCQkJDQ0NCwsLDw9/9uxZRETE8+fPX7x48fLly1evXr1+/frNmzdv3759"
    "9+5dZGTk+/fvo6KiPnz4EB0d/fHjx5iYmNjY2Li4uPj4+ISEhMTExKSkpOTk5JSUlNTU1E+fPqWlpX3+/Dk9PT0jIyMzM/PLly9Z"
    "WVnZ2dlfv3799u1bTk5Obm5uXl5efn7+9+/fCwoKCgsLi4qKiouLS0pKSktLf/z4UVZW9vPnz/Ly8l+/flVUVFRWVv7+/buqqqq6"
    "uvrPnz81NTV///6tra2tq6urr6//9+9fQ0NDY2NjU1NTc3NzS0tLa2trW1tbe3t7R0dHZ2dnV1dXd3d3T09Pb29vX19ff3//wMDA"
    "4ODg0NDQ8PDwyMjI6Ojo2NjY+Pj4xMTE5OTk1NTU9PT0zMzM7Ozs3Nzc/Pz8wsLC4uLi0tLS8vLyysoKiUQik8mrq6tra2vr6+sb"
    "Gxubm5sUCoVKpWIYBgA7ENqJ0B6E9iF0ECFWhI4idAKhUwidQYgdIU6EuBC6jNBVhK4jxIfQDYSEEBJBSBwhKYRkEJJHSAkhZYRu"
    "I6SG0F2E7iGkjZAuQgYIGSFkgpAZQpYIERAiImSPkBNCLgi5I+SJkDdCfgg9Rugp7cAMQSgcoQiEXtIO2He0I/cjQrEIJSCURDui"
    "P9MO7SyEviGUi9B3hAoRKkGoDKFyhCpppaCGVhP+IdSEUCtC7bRa0UsrGkO06jGO0BRCMwjNI7SE0ApCqwitI0T53+ctegTbEDAh"
    "2I5gJ4I9CPYhOIjgMK0inUDARitQeJniRMCF4BKCqwiu04rYDQRCCERolU0SgQyt0CkiUEZwG4EagrsINGnFUBeBPgIjWoU0Q2CJ"
    "wBoBEYE9rX66IHBH4Ekrqr4IHtNqbCCCEAThCCIQvETwmlaHoxBEI4hFEI8gCUEqgjQEGQiyaKU7F0E+gkJaPf+BoBxBJYIqBDW0"
    "av8PQROCFtopoAtBD4J+BIMIRhCMI5hEMINgHsEighUEZATrCCgIMASwBYARhwhgN8B+gMMAxwDYAM4AcABwAVwBuA7ADyAEIAYg"
    "BSAHoASgAqAOoAmgA6APYARgCmAJYANgD+AM4A7wEMAP4AlAEEAYwHOA1wCRANEAsQCJAKkA6QBZADkA3wGKAcoAKgCqAWoBGgBa"
    "ADoAegD6AYYBxgGmAeYBlgFWATZx/oWVy0RUykVVf4mpVYrf+S2hUS1174+01l8ZnVpZ3Xo5/X8KBo2KRk1Kxs03TVqVzdpULDpu"
    "W3aqWnep2XTfIfbetevTcOjXdBzQch7Udh3WcRu57zGq5zWm/3DcwGfCyHfywaMpY/9pkyczZgGz5oFzFsHzViHz1mELhGeLxIgl"
    "2xfLdi+XHV6vOL4hOb8lu0SSXd+vun9Y84he84xZfxi77h234Zuw4Ze4+Sh50z+F8iSV8vQTJfAzNSidGpJBDf2ChWVhz7KxiK/Y"
    "ixzsZS72Kg/e5MPb7/CuAN4XQVQxRJfAx1KI+QFxZRD/ExLKsaRfWHIFllKJffpNTauifq6mZvyhZv6hfKmhZP+lfK3d/Fa3mVu3"
    "kVe/kf9vvaBhvbBhrahxrbhptbSJ/KOZXNZC+tmy8qt1paJ1ubJt6XfbYlX7wp/2hZqO+b8dc7Wds3WdM/Vd0/+6phq7Jpu6J5q7"
    "x1u6x1q7R9t6Rtp7hjt6hjp7Brt6Brp7+v4rcz34n+7+7s6B7o7BrrahrtbhzuaRzqbRjsax9n/j7fUTbbWTrX+nWv9MtVRPN/+e"
    "aa6cbfo121g+11A2/+/HfH3JQl3RYl3hYu33pb/5SzW5S39ylqu/Lldlr/z+slKZQapIJ5WnkX5+IpWlkH8kk0sTySXxq8Vxq4Ux"
    "qwUfV79/WM2PWs2NXM15u/rtzWr2q9Wsl6tfnq9mRKymh6+mha5+CllNDVpNDiQnPSUnPCHHPybF+pFifEnR3qQPD1fee66881h+"
    "67b82nX5lfPSC6elCIfFZ/aLYbYLIcSFYMJ8oPXcU8s5f4vZx2YzfqYzPsbTDx9MeRpOehhMuulNuOiOO90fc9AetdMaIWoOEzSG"
    "re8OWaoPmqsNmN7uN1bpM7rVa3CzR0+pS0exU0u+Q1Ou/a5sm7pMq6pUi4pk002JRkXxBnnRf7IidVLCtRJCf8UEaoRvVAvwV/Hz"
    "VfLwVnBf/3Xl2s+L3GXnr5aeu1LCdrno2KXCQxe/7+PK33k+l5kzZyuHOWKzomOzoT9lt+WU49bTLttOuzOc8WI848N01o/prD/z"
    "uYDt54J3sIexsEfs5Hi5i+PNbs7IPZwf9nLG7Dsfv/980oELqQcvfD7ElXmYK5v14rcjl3KOX85ju5J/hvs7+7XC89eLuHhLLvOV"
    "cvP/4BH4yS9YLiBUISxSKSb6W1KsWkbij7zkX0WpWmWZ+tuy/9TlGjQUmrQUm3WUWvWU2wxvtRvf7jBV67K4022t0UO812un3eeo"
    "2++iP+hmOOT5YNjbZMTXbPSxxdhTq4kgwmQIcSrcbvq5w8xLp7k3rvOR7gsfPBc/PlyK81lO9FtJfkxKfUpKCyKlh5C/hJOzn5O/"
    "vVrNfbOaH7la8GGt6ONaSdzaj8T18pT1ik/rv9M3qr9s1GRv1uZs1udvNhRQmosprT8o7eXUzgpqdxW15w+19y+lr47S/48y0EAZ"
    "atocbtkcadsc7dgc69oY79mY6NuY7N+YGlyfHl6fHV2fG1+fn1xfmF5bnF1bml9bXlhbWVolrazSzs0k8uoyibxEIi+skOeXSbNL"
    "pJkl0tQiaXJhZXxhZWx+ZWRuZXh2eXB2eWBmuW96qXd6qXtqqWtyqWNysX1isXV8sWVssWlsoXF04d/IfO3QfM3gXNXAbGX/THnv"
    "TFnPdEn3VFHX1PeOybz2iW9tE9mt45nNY+lNo58aR1MaRpLqh+PrhmNrh6L/Dkb9GXhXPfCmqv/l776Iit6w8p7gsu6A0i7/4k6/"
    "wg7v7+2eeW1uOa3OX1vss5qJmU3W6Y0WnxtMP/17kFJvkFSnm/BXO65GM+aPenT17agq5cjfim8r5V5XSL/8JfW8XOLZT/HwMrHQ"
    "HyLBpcKBpUIBJQJPim88LuL3K+T1LeDx/n7dK5/bI++qe+4V19xLzjkXHb9x2X89b5fNScziIHw5Z5V51jLjjHn6KdPPbMapJ42S"
    "ThjEH9eNOabz4ahW5BHNN6x3Xx5WjzioGnZAJXi/csA+Rf+98n57ZL13S3vuknTfKe7CIuq4XdiOWcCGid+Kkdec4brJNm6jJMSR"
    "Qs/xaSvHZwaODCaOL8wc2Ts4vu3kyN3Nkb+Xo2A/R9FBjpLDHKWsnGVHOcuPc1ac5Px9irP6DGfNOc5aDs7685wNFzibLnK2XOZs"
    "u8rZce18J++FLn6uboGLPcKXekUv90lcGZC6OijDPSR/bViRZ0SZd1SFb0yVf/zOjUkNgal7gtM6QjO6wrMGInNGYvPG4otmEksW"
    "ksvWUis20it2MiQHWZKzPMlVgeyhSPZSIvvcXPVTXvVXWXt6ey1IdS1UbT1cff35nfWXGhtvNDfe3duI0tqM1t6Mvb+ZoEtJ0qOk"
    "6lPSDKgZhtQvD6jZJtRvZtRcc2q+JbXAmlpkQy2xpf6wp/50pP5yola6UKvcsGoPrMYLq/XG6n2wBj+s6THW8gRrC8A6grCuYKwn"
    "FOsLxwYisMEX2NArbOQNNvoWG4vExqOwyWhsKgabjsNm4rHZRGw+GRZSYTENltJhOQNIX4CcDavfYC0XNvJhswAohUAtBqwUgzIq"
    "Vk7BKjepVRvUP2uUv6uUevJmA2mzaXmzZWmjbXGjc2G9e369d3atf2ZtaHp1ZGp1bJI8MU6eHiPNjpLmR1YWh1ZWBpfJA8trfUur"
    "PYurXQvkjnly2xypZXalcWbl3/Ry3dTy38mlPxNLVeOLlWMLv0YXfo7M/xieLxmaKxqcLRiYzeufyemb+do7ndUzldk9ld41mdYx"
    "mdo2kdw6ntA8Ftc4GtMwEl0/HFU7FFkz+PbPwKuq/heVfRG/esPLe0LLuoNLuwJKOp8UdT4u6PDLb/fJa3uY0+rxtcUtq9nlS5NT"
    "RqPD5wa7T/+IyfU2ibXW8X8tY2vMP/4xjao2jqx68Pa34esK/Ze/dCPKdcJ/aoWW3Qv+oRFYeudJidrjott+hbd8Cm4+/K7kka/g"
    "lifnkivr9E3G/qu0bbYUIUvS6oukeYaEabr4g89ihmli+qmi91NEtJOFNZOE7iYKqcUL3o4TUI69oRTDL/+RX/YDn1QUr8R7HtFI"
    "HuG31wXeXON//ZFOKnaLdDyDdCKTTMoOmU87ZT/vls3YJ/flgFz2YfmcI/J5xxS+n1QoPKVYfEaxlF3pJ6fSL66blZduVl1R/nNN"
    "+S/PrTr+Ww0CKk1CKi2it9vEb7dLqnRIq3TK3OqSu9WjoNyrpNynfLNf5eag6s0hNaXhO0ojGoqj9xTHtRUm7itM6spP6ctPG8rN"
    "PpCbM5GdN5NdMJdZspRZtpb+/8C/MfWbKY1/C2qBFbWIQC2xof6wpf60p/5yoFY6UatcsGpXrMYdq/XE6r2wBm+syQdr8cPaHmMd"
    "/ljXU6wnEOsLwgZCsMEwbOgZNvIcG32Jjb3Gxt9ik5HYVBQ2HY3NxGCzcdh8Aiwkw2IqLKXBcjqQMoGcBatfYS0HNvJg8/v/4R+g"
    "FMNKqFgRBSvcpH7foOavU3LXKDmrlK/kzSzS5peVjYzljfSljbTF9U8L6ynz68lza4mzawkzq3HTq7FTqx8nydET5Khx0vsx0ruR"
    "lXeDy5H9S5G9i++7Ft53zEe1zUU1z35onP3wbya6bjq6Zupj9eTH3xMxv8Zjfo7F/hiNLR6JLRyO+z4UlzsY/20gPrs/IbMvIb03"
    "Ma0nMaU7MbErMb4zMaYj8UN7YmRb4tvWxFctic+bE581JYY2JgY1JD79l+Rfn+RXl+Rdm+RVk+T+J8mlOsmpKsn+dxKxMsm6Isny"
    "V5JZeZJJWfKDkhTDolT9gk+6+Wk6OZ+1vqZrZmXczcxQ/5yp+umLSkrWzcRsxfiv8rHfZD/mSEflSkbmib/NF339XfhFgWBE4Y3w"
    "Ir6QYp6gEp6AYr4nRfyPCgV8C4S8vwt75Yu654m75ko650g5/ndoyBGzFQhZilZfblpk3jLNUDFOVzVKUzf4dFc3VUMn5Z5WsrZm"
    "0v07ibpqCfq34//7nUcPW7cCAwMwMcH27cDCArt2wZ49sG8fHDgAhw4BKyscPQrHj8PJk3DqFJw5A+fOAQcHnD8PXFxw6RJcuQLc"
    "3HD9OvDyAj8/CAiAkBCIiICYGEhIgJQUyMiAnBwoKICSEigrg4oKqKqCujrcvQuamqClBTo6oKsL+vpgaAgPHoCJCZiZgYUFWFkB"
    "gQBEItjZgYMDODmBiwu4uYGHB3h5gbc3+PrCo0fg7w9Pn0JgIAQHQ2gohIdDRAS8eAGvXsGbN/DuHbx/Dx8+wMePEBsL8fGQmAjJ"
    "yZCaCmlpkJ4OmZmQlQVfv0JODuTlwffvUFgIxcVQWgplZVBeDhUV8Ps3VFdDTQ3U1kJ9PTQ0QFMTtLRAWxt0dEBXF/T0QF8fDAzA"
    "0BCMjMDYGExMwNQUzMzA3BwsLMDSEqysAJkMa2uwsQEUCvzXgcCf+Cv8Pf4p/h2+Bb4dvjW+D74nvj8+Cz4XPiM+Lz47vga+Er4e"
    "viq+Nh4BHgceDR4THhkeHx4lHiseMR43Hj2eA54Jng+eFZ4bniGeJ54tnjOeOZ4/rgKuBa4IrguuDq4RrhSuF64arh2uIK4jriau"
    "Ka4sri+uMq41rjiuO64+7gHuBO4H7gruDe4Q7hPuFu4Z7hzuH+4i7iXuKO4r7i7uMe407jfuOu49TgDOAU4DzgROBs4HTgnOCk4M"
    "zg1OD84QThLOE04VzhZOGM4ZThvOHE4ezh9OIc4iTiTOJU4nzihOKs4rTi3OLk4wzjFOM840TjbON045zjpOPM79f+3P/922UUdI"
    "AyEthHQQ0kPIECFjWs/GAiHr/9Gz8ULIB6FHtB5qAELBtJZqBK23+vp/NGySEfqEUDpCmQhlI5SDUD6tW1NM69T+P92aBoSaaQ3d"
    "DoS6EepDaJDWqhlDaPJ/tGo2EKLS0cG2bcDMDDt3wt69cPAgHDkCJ07A6dPAzg4XLsDly3DtGvDxgaAgiIqCpCTIyoKiIty6BWpq"
    "oKEB2tqgpwdGRmBqCpaWYGMD9vbg7Azu7v915/384MkTCAqCsDB4/hxev4bISIiOhrg4SEqCT58gIwOysyE3FwoKoKQEfv6Eykr4"
    "8wfq6qCxEVpbobMTenthcBBGR2FyEmZnYXERSCRYXwcqFf574q/w9/in+Hf4Fvh2+Nb4Pvie+P74LPhc+Iz4vPjs+Br4Svh6+Kr4"
    "2ngEeBx4NHhMeGR4fHiUeKx4xHjcePR4DngmeD54VnhueIZ4nni2eM545nj+uAq4FrgiuC64OrhGuFK4XrhquHa4griOuJq4priy"
    "uL64yrjWuOK47nR0GK1dhjuxRrv3s0KzZwGhOZpbU7Q7Q2O0W0RDCA3QHO2hNeI6aDY307pzuOv1CNXSIMBR+I3QLxoZZQiV0kAp"
    "pLX48mjtvq+0vl8mDak0WjMwmcZZPA04HLsPCL2nUfiG1kJ8QUMzHKFQGqmBtDajPw1fX5xjYSY/EabHokxPxJgCJJiCJJlCpJjC"
    "pBmfyTA+l2V8Kcf4WoHxrSLjeyXGDzcZPyozxt5ijFdhTLzNmKzGmKrOkHaHIf0uQ6YGQ5Ymw9d7DDnaDHk6jPm6jAX6TEUGTCVG"
    "zKXG28tMtpeb7aiw2PHbkqXKmuWPzc6/xJ11drvqHXY3OO5uct7T4rKn1W1vu8feTs993Q/39fjs7/PdP/DowKD/4aGnR4cDT4wG"
    "nxoLOzv+jHPiOdfky8tTr7mn3/LMRvLPRQnOfxRZiBVfjJdaSpRbTlZcSVUmp91eTVdfy9RYz9ba+HZ/M1efkm9ELTClFlpQi62p"
    "JUTqDwfqT2dquRu1wpNa6UOtekStfkKtCaTWhmJ1z/7795KG11hTJNb8AWuNwdrjsY5krOsT1p2O9X7B+r5hA3nYYAF1qIg6XEod"
    "KaOO/qKMVlLGqinjNZSJus3Jf5tTTZvTrRsz7RuzXRtzPRtz/evzg+sLI+uLY+tLk2vLM2src2ukxVXy8irtBzCJRF5ZIS8vk5aW"
    "SAuLK/MLK3Nzy7Ozy9Mzy1PTS5NTSxOTi+MTi6PjCyOjC8Mj80PD84NDc/2Dc30Ds739sz29M109M53d0x1d0+0dU61tky0tE03N"
    "442NY//+jdbXjdT+Hf77Z+hP9WD174HfFf2V5X2/ynrLS3vKSrp/FHWVFHQW53cU5rYXfGvLz27Ny2rJyWz+lt6Undb4JbUhI7n+"
    "c0Ldp7i/KTE1SdHVCVFVce8qY95URL8qj3rxMzLix7uw0jchxa+Cil4EFEQ8+R7+KC/UNzfY+1ug19enHln+rl8eOWf4OqZ7231+"
    "aPPJ0yrV3TzZ1STJxSjRST/e4X6cnVaMrcZHG/UP1rejrJTfWyi+M5N7ayL92ljilZHoSwOh53o3InR5w3WuhWldCb13MVjjfNAd"
    "jgB1dn/Vs49un/G9deqhMpun0gk3xeMu8kedZFntZQ7bSh0kSB6wEt9nIbbXVGS3sfAuI0EWfYEduvzM2nxM93gYNK5vU+feonqV"
    "/tZldPMu9zbNa9u0eLbd52XQ42Mw4GcwEmAwFmQwE2K0EGG0EmUkiDESJRjtJZkcpZicpZlcZZnc5Zi85Jm9FZl9lZgf3WT2V2YO"
    "UNkedHt7iOr2MPUdz+6yPNfc+VJr92vtPW/v74vU2x9lcCDa6FCM8eE4U9YE86NJlsdSrE58Ipz8TGTLsDv9xeFMttPZby7suW4c"
    "+e7nCzwvFD3kKvG59MPvcpk/d/lTnl9B/BUhQpXholUREtUvpf+8lqt5p1j7XrkuWrU+9s6/eM3GJO2mFN3mNIOW9AdtX0zbsy07"
    "cgid+bbdBQ49xc69pW59Pz37f3kPVPgN/vYfqgoY/hM0UhM6WvtsrO7F+L9XEw1vJ5reTzZHT7XGTLfFz3QkzXamznWnzfdkLPRl"
    "LfZ/WxzMXRr6vjxStDJaShovI0/8Ik9WkieryFN/yFN/ydN15Ol/5JlG8kwzebaVPNtOnuskz3WT5ntI832khQHSwhBpcYS0OEZa"
    "miAtTZGWZ0jLc6SVBdLKEon03x2apZWVhZXl+eXl2eWl6eWlyaXF8aWFscWFkcX5oYW5gYW5voXZ3vnZ7vmZzrnp9rnp1tmpltnJ"
    "ptnJhpmJ+pmJ2unxv9Njf6bGqqZGKyZHfk4M/RgfLB7tLxjpyxvuzRnqzh7syhzo+NzfntrbmtzTktDdHNvVGN3Z8L6j/l173eu2"
    "2hctNc+a/4Q1VQU3/g5oqPT/98uvvtyntsyrptS9utjld6Hjr+92P/NsfuRYlXw1L8oyKcg0yk/Xz027/y1VKytFIzNJPT3hdlrc"
    "rdQYpeRo+cQomfhIyZi3YtGvhaNeCkQ+53v7jOd12LWXIVefB11+FnAx7MmFkMecwY/YA33PPvU+7e/F9sjjhK/bUW8XVi+nQx4O"
    "B9zs9rkQ9zgRdjlYsdhbbrc1Z7IxZbA23mppRG9uQGeqR2dyn+6BNp2hFp2BJp3eXbr76nQ6qnRat+k0b9Fp3KS7o0inJo9U5ZCK"
    "DFKWQjclkKIYUhBFcsJIRhBJ30CSfEicF4ldRyLc/wvuXTPG"
)


def lookup_table(name: str):
    """The (256, 3) uint8 RGB table of colormap ``name`` (``name_r``: reversed), or None if matplotlib has no such map.

    The maps of :data:`NAMES` are built in (matplotlib is not imported for them); any
    other name is looked up in matplotlib, when it is installed.

    Parameters
    ----------
    name : str
        A matplotlib colormap name, optionally ending in ``_r``.

    Returns
    -------
    (256, 3) uint8 ndarray or None

    Examples
    --------
    >>> lookup_table("gray")[[0, 255]].tolist()
    [[0, 0, 0], [255, 255, 255]]
    >>> lookup_table("viridis_r")[0].tolist() == lookup_table("viridis")[-1].tolist()
    True
    """
    base, reverse = (name[:-2], True) if name.endswith("_r") else (name, False)
    if base in NAMES:
        table = np.frombuffer(zlib.decompress(base64.b64decode("".join(_TABLES))), dtype=np.uint8)
        table = table.reshape(len(NAMES), 256, 3)[NAMES.index(base)]
        return table[::-1].copy() if reverse else table.copy()
    try:
        from matplotlib import colormaps
    except ImportError:
        return None
    if name not in colormaps:
        return None
    return np.round(np.asarray(colormaps[name].resampled(256)(np.arange(256)))[:, :3] * 255).astype(np.uint8)
